"""The batched paired-humanoid environment: simulation + reference motion + term managers.

One world holds both partners of one clip, started at the same clip time. A task supplies the
terms (observation groups, weighted rewards, terminations) as functions of this environment;
the environment owns stepping, reference bookkeeping, reference-state initialisation (RSI),
hard-motion sampling and NaN recovery. Everything is batched over worlds (W) and humanoids
(H = 2); the step path has no host synchronisation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import torch

from reaction.humanoid import skeleton as sk
from reaction.humanoid.geometry import collision_capsules_b, collision_points_b, lowest_point_z, partner_overlap
from reaction.motion.library import MotionLibrary, MotionState
from reaction.sim import HUMANOIDS_PER_WORLD, PairedSimulation, SimConfig

Term = Callable[["PairedMotionEnv"], torch.Tensor]


@dataclass
class RewardTerm:
    """reward += weight * function(env, **params), a (W, H) tensor; a zero weight skips the term."""

    name: str
    function: Callable[..., torch.Tensor]
    weight: float
    params: dict = field(default_factory=dict)


@dataclass
class TerminationTerm:
    """function(env, **params) -> (W, H) bool; any humanoid ends its world's episode."""

    name: str
    function: Callable[..., torch.Tensor]
    params: dict = field(default_factory=dict)
    time_out: bool = False  # True: a time limit, the value is bootstrapped


@dataclass
class EnvConfig:
    sim: SimConfig = field(default_factory=SimConfig)
    observations: dict[str, list[Term]] = field(default_factory=dict)  # group -> (W, H, n) terms
    rewards: list[RewardTerm] = field(default_factory=list)
    terminations: list[TerminationTerm] = field(default_factory=list)
    action_scale: float = float(torch.pi)  # PD target = offset + action_scale * clip(action, -1, 1)
    residual_actions: bool = False  # offset = the reference's next joint angles (else 0: absolute targets)
    torque_feedforward: float = 0.0
    """residual actions only: the offset also holds this share of the reference's torques over kp
    (``reaction.sim.inverse_dynamics.reference_pd_feedforward``), so that a zero action makes the
    PD produce the torques the reference takes on its feet instead of sagging until it does"""
    velocity_feedforward: float = 0.0
    """residual actions only: the offset also holds this share of kd / kp times the reference's
    hinge velocities (the damping then acts on the velocity error)"""
    max_episode_s: float = 10.0
    random_start: bool = True  # RSI at a random clip time; False: every episode starts at t = 0
    max_start_overlap_m: float | None = 0.02
    """RSI starts only at clip frames where the partners' reference bodies overlap by at most this
    much (inscribed capsules; None: anywhere; set on the library through restrict_start_frames).
    Retargeting to our body shapes leaves the partners of some salsa frames 2 to 13 cm inside each
    other; started there, the contact solver pushes them apart with up to 26 kN in the first step."""
    hard_motion_sampling: bool = True
    """RSI draws start times where the policy fails: per one-second bin of every clip, failures
    counted at the bin of the failure time (``MotionLibrary.sample_starts``)"""
    hard_motion_uniform_fraction: float = 0.1  # share of starts drawn uniformly, so that every frame keeps being seen
    hard_motion_decay: float = 0.999
    """per control step: the failure counts forget with a time constant of ~1000 steps"""
    max_joint_speed_rad_s: float = 100.0
    """a world with a hinge faster than this has exploded (human joints stay under ~30 rad/s): it is
    reset and counted like a non-finite one"""
    seed: int = 0


class PairedMotionEnv:
    def __init__(self, config: EnvConfig, library: MotionLibrary):
        if library.num_persons != HUMANOIDS_PER_WORLD:
            raise ValueError(f"the paired environment needs two-person clips, the library holds {library.num_persons}-person clips")
        self.config = config
        self.sim = PairedSimulation(config.sim)
        self.device = self.sim.torch_device
        if library.device != self.device:
            raise ValueError(f"the motion library is on {library.device}, the simulation on {self.device}")
        self.library = library
        self._feedforward = config.residual_actions and bool(config.torque_feedforward or config.velocity_feedforward)
        if self._feedforward:
            self._set_pd_feedforward()
        self.num_worlds = self.sim.num_worlds
        self.dt = config.sim.control_dt
        self.max_episode_steps = int(round(config.max_episode_s / self.dt))
        self.generator = torch.Generator(device=self.device).manual_seed(config.seed)
        W = self.num_worlds
        self.clip_ids = torch.zeros(W, dtype=torch.long, device=self.device)
        self.clip_time = torch.zeros(W, device=self.device)  # reference time of the current state (s)
        self.episode_steps = torch.zeros(W, dtype=torch.long, device=self.device)
        self.actions = torch.zeros(W, HUMANOIDS_PER_WORLD, sk.NUM_DOFS, device=self.device)
        self.bin_failures = torch.zeros(library.num_bins, device=self.device)
        self.nan_resets = torch.zeros((), dtype=torch.long, device=self.device)
        self.exploded_resets = torch.zeros((), dtype=torch.long, device=self.device)
        self.episode_reward_sums: dict[str, torch.Tensor] = {}
        self.episode_reward_means: dict[str, torch.Tensor] = {}
        # (H, 24, 8, 3) and (H, 24): the collision geometry of actor and reactor, for reset lifting.
        geometry = [collision_points_b(humanoid) for humanoid in (config.sim.actor, config.sim.reactor)]
        self._collision_points_b = torch.stack([points for points, _ in geometry]).to(self.device)
        self._collision_radius_b = torch.stack([radius for _, radius in geometry]).to(self.device)
        self._reference: dict[int, MotionState] = {}
        if config.random_start and config.max_start_overlap_m is not None:  # only RSI draws start frames
            library.restrict_start_frames(self.reference_partner_overlap() <= config.max_start_overlap_m)
        self.reset_all()

    def _set_pd_feedforward(self) -> None:
        """Compute the feed-forward of every library clip once (inverse dynamics batched over the
        library's frames on a GPU; on the CPU, MuJoCo's C library on all cores)."""
        from reaction.sim.inverse_dynamics import library_pd_feedforward

        engine = None
        if self.config.torque_feedforward:
            from reaction.sim.mujoco_rollout import MujocoRollout

            engine = MujocoRollout(replace(self.config.sim, num_worlds=1, device="cpu", cpu_solver="mujoco"), threads=1)
        try:
            self.library.set_pd_feedforward(
                library_pd_feedforward(engine, self.library.clips, self.config.torque_feedforward, self.config.velocity_feedforward, self.device)
            )  # fmt: skip
        finally:
            if engine is not None:
                engine.close()

    def reference_partner_overlap(self, frames_per_chunk: int = 2048) -> torch.Tensor:
        """(total_frames,) deepest overlap (m) of the partners' bodies in every library frame (<= 0: apart)."""
        capsules = [collision_capsules_b(humanoid) for humanoid in (self.config.sim.actor, self.config.sim.reactor)]
        ends_b = torch.stack([ends for ends, _ in capsules]).to(self.device)
        radius_b = torch.stack([radius for _, radius in capsules]).to(self.device)
        body_pos_w, body_quat_w = self.library.frames["body_pos_w"], self.library.frames["body_quat_w"]
        return torch.cat([
            partner_overlap(body_pos_w[first : first + frames_per_chunk], body_quat_w[first : first + frames_per_chunk], ends_b, radius_b)
            for first in range(0, self.library.total_frames, frames_per_chunk)
        ])  # fmt: skip

    # ------------------------------------------------------------------------------------------
    # State accessors the terms use: simulated (W, H, 24, ...) and reference at step offsets.
    @property
    def body_pos_w(self) -> torch.Tensor:
        return self.sim.body_pos_w

    @property
    def body_quat_w(self) -> torch.Tensor:
        return self.sim.body_quat_w

    @property
    def body_lin_vel_w(self) -> torch.Tensor:
        return self.sim.body_lin_vel_w

    @property
    def body_ang_vel_w(self) -> torch.Tensor:
        return self.sim.body_ang_vel_w

    def reference(self, offset_steps: int = 0) -> MotionState:
        """Reference of both partners at clip_time + offset_steps control steps (cached per step)."""
        if offset_steps not in self._reference:
            self._reference[offset_steps] = self.library.query(self.clip_ids, self.clip_time + offset_steps * self.dt)
        return self._reference[offset_steps]

    # ------------------------------------------------------------------------------------------
    def reset_all(self) -> dict[str, torch.Tensor]:
        self.reset(torch.ones(self.num_worlds, dtype=torch.bool, device=self.device))
        return self.observations()

    def reset(self, world_mask: torch.Tensor) -> None:
        """Reference-state initialisation of the worlds in ``world_mask`` (W,) bool, on device."""
        margin = 2 * self.dt
        if self.config.random_start and self.config.hard_motion_sampling:
            new_clips, new_times = self.library.sample_starts(
                self.num_worlds, self.bin_failures, self.config.hard_motion_uniform_fraction, end_margin_s=margin, generator=self.generator
            )
        else:
            new_clips = self.library.sample_clips(self.num_worlds, self.generator)
            if self.config.random_start:
                new_times = self.library.sample_times(new_clips, end_margin_s=margin, generator=self.generator)
            else:
                new_times = torch.zeros(self.num_worlds, device=self.device)
        self.clip_ids = torch.where(world_mask, new_clips, self.clip_ids)
        self.clip_time = torch.where(world_mask, new_times, self.clip_time)
        self.episode_steps = torch.where(world_mask, torch.zeros_like(self.episode_steps), self.episode_steps)
        self._place_at_reference(world_mask)

    def _place_at_reference(self, world_mask: torch.Tensor) -> None:
        """Simulated state := reference state at clip_time, for the worlds in ``world_mask``.

        A humanoid whose reference pose reaches into the ground (mocap noise: a few cm on about
        one salsa frame in ten) is lifted until it just touches it; the contact solver would
        otherwise push it out at up to 0.5 m/s in the first step."""
        self._reference.clear()
        ref = self.reference(0)
        lowest = lowest_point_z(ref.body_pos_w, ref.body_quat_w, self._collision_points_b, self._collision_radius_b)  # (W, H)
        root_pos_w = ref.root_pos_w.clone()
        root_pos_w[..., 2] += (-lowest).clamp(min=0.0)
        self.sim.reset_masked(
            world_mask,
            root_pos_w=root_pos_w,
            root_quat_w=ref.root_quat_w,
            joint_angles=ref.joint_angles,
            root_lin_vel_w=ref.body_lin_vel_w[:, :, 0],
            root_ang_vel_w=ref.body_ang_vel_w[:, :, 0],
            joint_velocities=ref.joint_velocities,
        )
        self.actions = torch.where(world_mask[:, None, None], torch.zeros_like(self.actions), self.actions)

    def start_clips(self, clip_ids: torch.Tensor, times_s: torch.Tensor | None = None, world_mask: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Evaluation: put world w at clip ``clip_ids[w]``, time ``times_s[w]`` (default 0), for
        every world or those in ``world_mask`` (W,) bool (the others keep their clip, time and state)."""
        mask = torch.ones(self.num_worlds, dtype=torch.bool, device=self.device) if world_mask is None else world_mask.to(self.device)
        times = torch.zeros(self.num_worlds, device=self.device) if times_s is None else times_s.to(self.device, self.clip_time.dtype)
        self.clip_ids = torch.where(mask, clip_ids.to(self.device, torch.long), self.clip_ids)
        self.clip_time = torch.where(mask, times, self.clip_time)
        self.episode_steps = torch.where(mask, torch.zeros_like(self.episode_steps), self.episode_steps)
        self._place_at_reference(mask)
        return self.observations()

    # ------------------------------------------------------------------------------------------
    def step(self, actions: torch.Tensor, auto_reset: bool = True):
        """Advance one control step with (W, H, 69) actions in [-1, 1].

        Returns observations (dict of (W, H, n)), reward (W, H), reset (W,) worlds that ended,
        time_out (W, H) per humanoid (bootstrapped ends), and a log dict of 0-d tensors.
        """
        self.advance(actions)
        log: dict[str, torch.Tensor] = {}
        reward = torch.zeros(self.num_worlds, HUMANOIDS_PER_WORLD, device=self.device)
        for term in self.config.rewards:
            if term.weight == 0.0:
                continue
            weighted = term.weight * term.function(self, **term.params)
            reward = reward + weighted
            self.episode_reward_sums[term.name] = self.episode_reward_sums.get(term.name, torch.zeros_like(weighted)) + weighted
            log[f"Reward/{term.name}"] = weighted.mean()  # its share of the per-step reward

        failed = torch.zeros(self.num_worlds, HUMANOIDS_PER_WORLD, dtype=torch.bool, device=self.device)
        timed_out = torch.zeros_like(failed)
        for term in self.config.terminations:
            fired = term.function(self, **term.params)
            log[f"Termination/{term.name}"] = fired.float().mean()
            if term.time_out:
                timed_out |= fired
            else:
                failed |= fired
        clip_over = self.clip_time >= self.library.clip_duration_s[self.clip_ids] - 0.5 * self.dt
        long_enough = self.episode_steps >= self.max_episode_steps
        timed_out |= (clip_over | long_enough)[:, None]
        # A NaN or an explosion in one world's physics resets that world only, and is counted.
        finite = torch.isfinite(self.sim.body_pose_w).reshape(self.num_worlds, -1).all(-1)
        joint_speed = torch.nan_to_num(self.sim.joint_velocities.abs(), nan=0.0).reshape(self.num_worlds, -1).amax(-1)
        exploded = finite & (joint_speed > self.config.max_joint_speed_rad_s)
        broken = ~finite | exploded
        self.nan_resets += (~finite).sum()
        self.exploded_resets += exploded.sum()
        log["Episode/nan_resets_total"] = self.nan_resets.float()
        log["Episode/exploded_resets_total"] = self.exploded_resets.float()
        log["Episode/unstable_worlds_per_step"] = broken.float().mean()
        reward = torch.where(broken[:, None], torch.zeros_like(reward), torch.nan_to_num(reward))
        failed |= broken[:, None]

        world_done = failed.any(-1) | timed_out.any(-1)
        # The partner of a failed humanoid did not fail: its episode is cut short, so bootstrap it.
        time_out = world_done[:, None] & ~failed
        if self.config.hard_motion_sampling:
            # Forget old failures: starts follow what the policy fails at now, not what it failed
            # at in its first iterations (everywhere).
            self.bin_failures.mul_(self.config.hard_motion_decay)
            failure_bins = self.library.time_bins(self.clip_ids, self.clip_time)
            self.bin_failures.index_add_(0, failure_bins, failed.any(-1).float())
        # Per-episode sum of each reward term, averaged over recently ended episodes (an average
        # that moves only on steps where episodes end, so that steps without any do not dilute it).
        ended = world_done[:, None].expand_as(reward).float()
        episodes = ended.sum()
        for name, sums in self.episode_reward_sums.items():
            mean = (sums * ended).sum() / episodes.clamp_min(1.0)
            previous = self.episode_reward_means.get(name, mean)
            self.episode_reward_means[name] = torch.where(episodes > 0, 0.9 * previous + 0.1 * mean, previous)
            log[f"Episode_Reward/{name}"] = self.episode_reward_means[name]
            sums.mul_(1.0 - ended)
        if auto_reset:
            self.reset(world_done)
        return self.observations(), reward, world_done, time_out, log

    def advance(self, actions: torch.Tensor) -> None:
        """The physics and clock of ``step`` without its rewards, terminations and resets: for
        rollouts that score themselves (demonstration generation). ``observations()`` after it
        equals ``step``'s."""
        self.actions = actions.clamp(-1.0, 1.0)
        targets = self.config.action_scale * self.actions
        if self.config.residual_actions:
            targets = targets + self.reference(1).joint_angles
            if self._feedforward:
                targets = targets + self.reference(1).pd_feedforward
        self.sim.step(targets)
        self.clip_time = self.clip_time + self.dt
        self.episode_steps += 1
        # The old "one step ahead" reference is the new "now": keep it instead of querying again.
        self._reference = {offset - 1: state for offset, state in self._reference.items() if offset >= 1}

    def observations(self) -> dict[str, torch.Tensor]:
        return {group: torch.cat([term(self) for term in terms], dim=-1) for group, terms in self.config.observations.items()}
