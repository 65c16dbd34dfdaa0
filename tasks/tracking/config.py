"""Tracking task: a config factory for the paired environment and its PPO settings.

Deviations from the project's tracker spec, and why:
- Observations are normalised by rsl-rl's running mean/std but not clipped to +-5 (rsl-rl's
  normaliser has no clip); the terms are bounded in practice (positions in metres, unit 6D).
- The critic sees the policy observation (no privileged extras yet).
- Early termination uses 0.5 m (the spec's looser variant): with short training budgets the
  0.25 m threshold ends almost every early episode before the policy can learn to balance.
- Action std is learned, starting at 0.5 in action units (0.25 rad around the reference), with an
  entropy bonus of 0.005 (mjlab's tracking values: init std 1.0, entropy 0.005, learning rate 1e-3
  adaptive at KL 0.01). The spec's fixed exp(-2.9) = 0.055 needs far longer training to explore,
  and at the earlier 0.15 the adaptive schedule held the learning rate at its 1.5e-5 floor: rsl-rl
  sums the KL over all 69 action dimensions, so a small std makes every step look large.
- Actions are residual by default: PD target = reference angles at t+1 + 0.5 rad * a. With the
  spec's absolute targets (pi * a; ``residual_actions=False``) an untrained policy drives every
  joint to the T-pose and ends each episode within a few steps; the residual form starts from
  plain reference PD and learns balance corrections, which fits our short GPU budgets. The
  applied PD targets (what demonstrations record) are absolute joint angles either way.
- The residual's offset also holds the reference's PD feed-forward (tau / kp + kd / kp * reference
  hinge velocity, ``reaction.sim.inverse_dynamics``): plain reference PD sags under load and lags
  a moving joint; with it a zero action fails in 1.35% of humanoid steps from reset states instead
  of 2.02% (salsa and built-ins, README), so PPO starts from a better base.
- The learning rate starts at 1e-3 and follows rsl-rl's adaptive schedule (KL target 0.01, bounds
  1e-5 to 1e-2), which can leave the spec's 2e-5 to 1e-4 band; ``--ppo.schedule fixed`` keeps it.
  rsl-rl logs the rate it uses (Loss/learning_rate). The value loss is not clipped (see PpoConfig).
- Hard-motion sampling picks start times, not clips: by recent failures per one-second bin of
  every clip, plus 10% uniform (mjlab's adaptive sampling). Salsa episodes last about 0.6 s, so
  nearly every episode of every clip failed and per-clip rates could not tell clips apart.
- Power is not penalised in an episode's first 3 steps (PHC): the PD loop settles from the
  reference state then.
- Reference-state initialisation skips frames where the partners' retargeted bodies overlap by
  more than 2 cm (2 to 26% of each salsa clip's frames): such a state is not physical, and the
  contact solver's first step throws the partners apart.
- Power penalty weight -0.0001 instead of -0.0005: early exploration draws ~1.5 kW per humanoid
  (measured on an H100 run), so -0.0005 made the per-step reward negative (-0.75 power vs at most
  +1 tracking) and an early termination the better deal for PPO.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import torch
import tyro

from envs.paired_env import EnvConfig, PairedMotionEnv, RewardTerm, TerminationTerm
from reaction.sim import SimConfig, SolverConfig
from tasks.tracking import terms


@dataclass(frozen=True)
class TrackingRewardConfig:
    """Weights and sharpness k of exp(-k * mean squared error) per term (spec: PHC values); a
    zero weight leaves the term out."""

    position_weight: float = 0.5
    position_k: float = 100.0
    rotation_weight: float = 0.3
    rotation_k: float = 10.0
    linear_velocity_weight: float = 0.1
    linear_velocity_k: float = 0.1
    angular_velocity_weight: float = 0.1
    angular_velocity_k: float = 0.1
    power_weight: float = -0.0001
    power_skip_steps: int = 3
    """no power penalty in an episode's first steps (the PD loop settles from the reset state)"""
    local_position_weight: float = 0.0
    """root-relative body positions (terms.body_local_position_reward); 0: not computed"""
    local_position_k: float = 100.0


LEGACY_TASK_VALUES = {"torque_feedforward": 0.0, "velocity_feedforward": 0.0}
"""task fields added after checkpoints were trained, with the behaviour those checkpoints had"""


@dataclass(frozen=True)
class TrackingTaskConfig:
    """The tracking task. Worlds, device and seed come from the command's own --num-envs,
    --device and --seed (they are not options of their own there)."""

    num_worlds: Annotated[int, tyro.conf.Suppress] = 2
    device: Annotated[str, tyro.conf.Suppress] = "cpu"
    rewards: TrackingRewardConfig = field(default_factory=TrackingRewardConfig)
    termination_distance_m: float = 0.5
    """an episode ends once any body (feet excepted) is this far from its reference (m)"""
    max_episode_s: float = 10.0
    """longest episode (s); a clip's end also ends it"""
    random_start: bool = True
    """reference-state initialisation at a random clip time (else every episode starts at 0)"""
    max_start_overlap_m: float | None = 0.02
    """RSI skips frames where the partners' reference bodies overlap by more (m); None: anywhere"""
    hard_motion_sampling: bool = True
    """start times drawn by recent failures per one-second bin (plus 10% uniform)"""
    residual_actions: bool = True
    """PD target = next reference angles + action_scale * action (else action_scale = pi, absolute)"""
    action_scale: float = 0.5
    """rad per action unit of the residual"""
    torque_feedforward: float = 1.0
    """share of the reference's torques (over kp) in the residual's offset, as the sampling
    tracker's: with it a zero action holds a loaded joint at its reference instead of letting it
    sag until the PD error makes the torque (``EnvConfig.torque_feedforward``)"""
    velocity_feedforward: float = 1.0
    """share of kd / kp times the reference's hinge velocities in the residual's offset"""
    seed: Annotated[int, tyro.conf.Suppress] = 0
    cpu_solver: str = "warp"
    """on the CPU: warp (MuJoCo-Warp kernels) or mujoco (MuJoCo's C library, one world)"""
    solver_iterations: int = 10
    """MuJoCo solver iteration cap. Under the tracker (64 salsa worlds, 30 steps, on the CPU),
    the solver converges (tolerance 1e-8) in 6 iterations on average; the slowest world of a
    step needs 11 on average. A cap of 10 cuts 4% of world-substeps short and ended as many
    episodes as a cap of 50 (89 each). mjlab trains humanoid tracking with 10. On the GPU every
    world waits for the slowest one, so the cap sets the cost of a step."""

    @classmethod
    def from_dict(cls, values: dict, **overrides) -> TrackingTaskConfig:
        """Inverse of dataclasses.asdict (as stored in checkpoints), with overrides; a field a
        checkpoint predates takes the value it was trained under (LEGACY_TASK_VALUES)."""
        values = {**LEGACY_TASK_VALUES, **values, **overrides}
        if isinstance(values.get("rewards"), dict):
            values["rewards"] = TrackingRewardConfig(**values["rewards"])
        return cls(**values)


def _sim_state(env: PairedMotionEnv):
    return env.body_pos_w, env.body_quat_w, env.body_lin_vel_w, env.body_ang_vel_w


def policy_observation(env: PairedMotionEnv) -> torch.Tensor:
    """(W, H, 934): self part (358) and goal part against the next reference frame (576)."""
    ref = env.reference(1)
    state = _sim_state(env)
    goal = terms.goal_observation(*state, ref.body_pos_w, ref.body_quat_w, ref.body_lin_vel_w, ref.body_ang_vel_w)
    return torch.cat([terms.self_observation(*state), goal], dim=-1)


# Term functions: the environment calls each as function(env, **params) (mjlab's RewTerm style);
# they only pick the simulated and reference tensors the pure terms in ``terms`` take.
def body_position(env: PairedMotionEnv, k: float) -> torch.Tensor:
    return terms.body_position_reward(env.body_pos_w, env.reference(0).body_pos_w, k)


def body_rotation(env: PairedMotionEnv, k: float) -> torch.Tensor:
    return terms.body_rotation_reward(env.body_quat_w, env.reference(0).body_quat_w, k)


def linear_velocity(env: PairedMotionEnv, k: float) -> torch.Tensor:
    return terms.velocity_reward(env.body_lin_vel_w, env.reference(0).body_lin_vel_w, k)


def angular_velocity(env: PairedMotionEnv, k: float) -> torch.Tensor:
    return terms.velocity_reward(env.body_ang_vel_w, env.reference(0).body_ang_vel_w, k)


def power(env: PairedMotionEnv, skip_steps: int) -> torch.Tensor:
    return terms.power_penalty(env.sim.joint_torque, env.sim.joint_velocities, env.episode_steps[:, None], skip_steps)


def body_local_position(env: PairedMotionEnv, k: float) -> torch.Tensor:
    ref = env.reference(0)
    return terms.body_local_position_reward(env.body_pos_w, env.body_quat_w, ref.body_pos_w, ref.body_quat_w, k)


def far_from_reference(env: PairedMotionEnv, threshold_m: float) -> torch.Tensor:
    return terms.far_from_reference(env.body_pos_w, env.reference(0).body_pos_w, threshold_m)


def make_tracking_env_config(task: TrackingTaskConfig = TrackingTaskConfig()) -> EnvConfig:
    r = task.rewards
    rewards = [
        RewardTerm("body_position", body_position, r.position_weight, {"k": r.position_k}),
        RewardTerm("body_rotation", body_rotation, r.rotation_weight, {"k": r.rotation_k}),
        RewardTerm("linear_velocity", linear_velocity, r.linear_velocity_weight, {"k": r.linear_velocity_k}),
        RewardTerm("angular_velocity", angular_velocity, r.angular_velocity_weight, {"k": r.angular_velocity_k}),
        RewardTerm("power", power, r.power_weight, {"skip_steps": r.power_skip_steps}),
        RewardTerm("body_local_position", body_local_position, r.local_position_weight, {"k": r.local_position_k}),
    ]
    terminations = [TerminationTerm("far_from_reference", far_from_reference, {"threshold_m": task.termination_distance_m})]
    return EnvConfig(
        sim=SimConfig(
            num_worlds=task.num_worlds,
            device=task.device,
            check_inputs=False,
            seed=task.seed,
            cpu_solver=task.cpu_solver,
            solver=SolverConfig(iterations=task.solver_iterations),
        ),
        observations={"policy": [policy_observation]},
        rewards=rewards,
        terminations=terminations,
        max_episode_s=task.max_episode_s,
        random_start=task.random_start,
        max_start_overlap_m=task.max_start_overlap_m,
        hard_motion_sampling=task.hard_motion_sampling,
        residual_actions=task.residual_actions,
        action_scale=task.action_scale if task.residual_actions else float(torch.pi),
        torque_feedforward=task.torque_feedforward,
        velocity_feedforward=task.velocity_feedforward,
        seed=task.seed,
    )


@dataclass
class PpoConfig:
    """PPO settings handed to rsl-rl (see the tracker spec's starting point)."""

    num_steps_per_env: int = 32
    learning_rate: float = 1e-3
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    entropy_coef: float = 0.005
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    max_grad_norm: float = 1.0
    hidden_dims: tuple[int, ...] = (1024, 512, 256)
    activation: str = "elu"
    init_std: float = 0.5
    clipped_value_loss: bool = False
    """rsl-rl's value clipping bounds each update's value change by clip_param (0.2), while the
    returns are about 10: off, so that the critic can follow them"""
    save_interval: int = 50


def rsl_rl_train_config(ppo: PpoConfig, run_name: str = "tracker") -> dict:
    """The dict rsl-rl's OnPolicyRunner reads (the only place dicts are used)."""
    model = {"class_name": "rsl_rl.models.MLPModel", "hidden_dims": list(ppo.hidden_dims), "activation": ppo.activation, "obs_normalization": True}
    return {
        "num_steps_per_env": ppo.num_steps_per_env,
        "save_interval": ppo.save_interval,
        "run_name": run_name,
        "logger": {"class_name": "envs.rsl_rl_env.ScalarLogWriter"},
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "check_for_nan": False,  # the environment resets NaN worlds itself and counts them
        "algorithm": {
            "class_name": "rsl_rl.algorithms.PPO",
            "learning_rate": ppo.learning_rate,
            "schedule": ppo.schedule,
            "desired_kl": ppo.desired_kl,
            "gamma": ppo.gamma,
            "lam": ppo.lam,
            "clip_param": ppo.clip_param,
            "entropy_coef": ppo.entropy_coef,
            "num_learning_epochs": ppo.num_learning_epochs,
            "num_mini_batches": ppo.num_mini_batches,
            "max_grad_norm": ppo.max_grad_norm,
            "value_loss_coef": 1.0,
            "use_clipped_value_loss": ppo.clipped_value_loss,
        },
        "actor": {**model, "distribution_cfg": {"class_name": "rsl_rl.modules.GaussianDistribution", "init_std": ppo.init_std}},
        "critic": dict(model),
    }
