"""Where a tracker checkpoint fails: early terminations per humanoid step, by clip and by partner contact.

    python -m benchmarks.tracker_failures --checkpoint assets/tracker/in_progress/tracker.pt \
        --motions outputs/salsa_clips/60_0{1..7}.npz --num-envs 128 --steps 40 --json OUT.json

The training environment (random start times, early termination, resets) is stepped under the
checkpoint's policy and, from the same first states, under plain reference PD (zero residual
actions); later resets follow each one's failures. ``--action-noise K...`` adds runs under the
policy's mean plus K times its learned std times Gaussian draws (K = 1 is PPO's own exploration),
which tells how many of the training's failures the noise makes. Hard-motion sampling is off:
clips are drawn as the library weights them. A humanoid counts as touching its partner at a step when a partner
contact force above 1 N acted on any of its bodies within the last ``contact_window`` steps; the
failure rate is then split into touching and apart, which tells whether failures come from the
interaction (retargeted partners that overlap, a push) or from the tracking itself.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

from reaction.io.files import atomic_write_text

CONTACT_FORCE_N = 1.0


@dataclass
class TrackerFailuresArgs:
    checkpoint: Path = Path("assets/tracker/in_progress/tracker.pt")
    motions: tuple[Path, ...] = ()
    builtin: bool = True
    num_envs: int = 128
    """humanoids (two per world)"""
    steps: int = 40
    contact_window: int = 5
    device: str = "cpu"
    feedforward: bool = False
    """run with the reference's PD feed-forward in the residual's offset (``TrackingTaskConfig.torque_feedforward``
    and ``velocity_feedforward`` at 1), whatever the checkpoint was trained with: reference PD then
    means targets that produce the reference's torques"""
    action_noise: tuple[float, ...] = ()
    """also run the policy with this many learned stds of Gaussian exploration noise (1: PPO's own)"""
    json: Path | None = None


def run(args: TrackerFailuresArgs) -> dict:
    from reaction.humanoid import skeleton as sk
    from tasks.tracking.clips import load_clips
    from tasks.tracking.policy import learned_action_std, load_tracker, torch_device
    from tasks.tracking.terms import power_penalty

    if args.num_envs < 2 or args.num_envs % 2:
        raise ValueError(f"--num-envs counts humanoids and must be even (two per world), got {args.num_envs}")
    device = torch_device(args.device)
    clips = load_clips(args.motions, args.builtin)
    feedforward = {"torque_feedforward": 1.0, "velocity_feedforward": 1.0} if args.feedforward else {}
    loaded = load_tracker(args.checkpoint, clips, args.num_envs // 2, args.device, hard_motion_sampling=False, **feedforward)
    saved, task, env, vec_env, actor = loaded.saved, loaded.task, loaded.env, loaded.vec_env, loaded.actor
    worlds, clip_count = env.num_worlds, len(clips)

    std = learned_action_std(saved, device)

    def rollout(policy: bool, noise: float = 0.0) -> dict:
        env.generator.manual_seed(task.seed)  # every rollout starts from the same states (later resets follow their failures)
        noise_generator = torch.Generator(device=device).manual_seed(task.seed + 1)
        obs = env.reset_all()
        steps_since_contact = torch.full((worlds, 2), args.contact_window + 1, dtype=torch.long, device=device)
        failures = torch.zeros(2, device=device)  # [touching, apart]
        humanoid_steps = torch.zeros(2, device=device)
        clip_failures = torch.zeros(clip_count, device=device)
        clip_steps = torch.zeros(clip_count, device=device)
        power_sum = torch.zeros((), device=device)  # W, summed over humanoid steps: what the power penalty sees
        with torch.inference_mode():
            for _ in range(args.steps):
                actions = actor(vec_env.flatten_observations(obs)).view(worlds, 2, -1) if policy else torch.zeros(worlds, 2, sk.NUM_DOFS, device=device)
                if noise:
                    actions = actions + noise * std * torch.randn(actions.shape, generator=noise_generator, device=device)
                obs, _, world_done, time_out, _ = env.step(actions, auto_reset=False)
                power_sum += power_penalty(env.sim.joint_torque, env.sim.joint_velocities).sum()
                touched = env.sim.partner_force_w.norm(dim=-1).amax(-1) > CONTACT_FORCE_N  # (W, 2)
                steps_since_contact = torch.where(touched, torch.zeros_like(steps_since_contact), steps_since_contact + 1)
                touching = steps_since_contact <= args.contact_window
                failed = world_done[:, None] & ~time_out
                for column, mask in enumerate((touching, ~touching)):
                    failures[column] += (failed & mask).sum()
                    humanoid_steps[column] += mask.sum()
                clip_failures.index_add_(0, env.clip_ids, failed.sum(-1).float())
                clip_steps.index_add_(0, env.clip_ids, torch.full((worlds,), 2.0, device=device))
                steps_since_contact[world_done] = args.contact_window + 1  # a reset starts apart
                env.reset(world_done)
        total_failures, total_steps = float(failures.sum()), float(humanoid_steps.sum())
        return {
            "failures": int(total_failures),
            "failures_per_humanoid_step": total_failures / total_steps,
            "mean_power_w": float(power_sum) / (worlds * 2 * args.steps),
            "touching_partner": {"humanoid_steps": int(humanoid_steps[0]), "failures": int(failures[0]), "failures_per_humanoid_step": float(failures[0] / humanoid_steps[0].clamp_min(1))},
            "apart": {"humanoid_steps": int(humanoid_steps[1]), "failures": int(failures[1]), "failures_per_humanoid_step": float(failures[1] / humanoid_steps[1].clamp_min(1))},
            "failures_per_humanoid_step_by_clip": {clip.name: float(clip_failures[i] / clip_steps[i]) if clip_steps[i] > 0 else None for i, clip in enumerate(clips)},
        }  # fmt: skip

    result = {
        "checkpoint": str(args.checkpoint),
        "iteration": int(saved.get("iter", -1)),
        "num_envs": args.num_envs,
        "steps": args.steps,
        "device": str(device),
        "contact_window_steps": args.contact_window,
        "feedforward": args.feedforward,
        "policy": rollout(policy=True),
        "reference_pd": rollout(policy=False),
        "learned_action_std_mean": float(std.mean()),
        "policy_with_noise": {f"{noise:g}": rollout(policy=True, noise=noise) for noise in args.action_noise},
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.json is not None:
        atomic_write_text(args.json, text + "\n")
    return result


if __name__ == "__main__":
    import tyro

    run(tyro.cli(TrackerFailuresArgs))
