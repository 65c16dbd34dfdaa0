"""A tracker that needs no training: sampling-based tracking of both partners (SAMCON-style).

The clip is advanced in windows of a few control steps. For every kept ("elite") state, perturbed
PD targets for the window are sampled around the reference angles (plus the feed-forward that makes
the PD produce the torques the reference takes on its feet, ``reaction.sim.inverse_dynamics``, and
its joint velocities' damping), all of them are simulated from
that state at once (both partners in each world), scored by the tracking cost, and the best few
end states are kept for the next window (Liu et al. 2010, "Sampling-based contact-rich motion
control"; the cost terms follow the RL tracker's reward terms). At the clip's end the best path is
traced back; its PD targets, replayed from the clip's first state, are the demonstration: states
and actions are physically consistent by construction.

Each sample is a plan over a short horizon (a few windows, receding-horizon predictive sampling as
in MuJoCo MPC): target offsets at the window boundaries, blended linearly in between, scored over
the whole horizon, of which only the first window is committed. A child continues its parent's
plan, shifted by one window, with noise on its knots, so that a correction that helped keeps being
applied and a fall the window alone would not show yet is avoided. Every parent also gets one
unperturbed child.

On the CPU the rollouts run on MuJoCo's C library (``reaction.sim.mujoco_rollout``), whose warm
starts are carried along, so the replay reproduces the search bit for bit. On a GPU they run as the
worlds of the batched simulation (``reaction.sim.batched_rollout``), one world per sample.
``track_many`` steps several clips' searches together, all their samples in one batch per window:
a GPU is latency-bound at a few thousand worlds, so more clips at once give more clips per minute
where more samples on one clip would not.

Shapes: T frames of the clip, H = 2 persons, D = 69 hinges, B rollouts per window, E elites,
C searches stepped together, S samples per search, K knots per plan.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
import torch
import tyro

from reaction.humanoid import skeleton as sk
from reaction.humanoid.geometry import (
    body_mass_properties,
    center_of_mass_w,
    collision_points_b,
    lowest_point_z,
    sole_corners_b,
    sole_corners_z,
)
from reaction.humanoid.kinematics import HumanoidKinematics
from reaction.metrics.balance import GRAVITY_M_S2
from reaction.motion.clip import InteractionClip
from reaction.sim.batched_rollout import SimulationRollout
from reaction.sim.inverse_dynamics import reference_pd_feedforward
from reaction.sim.mujoco_rollout import ContactForces, MujocoRollout, WorldState
from reaction.sim.paired import HUMANOIDS_PER_WORLD, SimConfig

# Bodies whose hinges (3 each, into the body from its parent) carry the balance.
LEG_AND_TRUNK_BODIES = ("L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe", "Torso", "Spine", "Chest")


@dataclass(frozen=True)
class SamplingTrackerConfig:
    samples: Annotated[int, tyro.conf.Suppress] = 256
    """rollouts per window (all elites' children together); `physreaction track --samples`"""
    elites: int = 8
    """end states kept per window. Fewer, deeper lineages: on the 13-clip benchmark at 128 rollouts,
    8 elites tracked 3.16 s per clip on average against 2.91 s with 16 (longer on 9 of 13 clips)"""
    window_steps: int = 3
    """control steps per window (0.1 s at 30 Hz): what a search commits at a time"""
    horizon_windows: int = 6
    """windows each sample looks ahead (its cost covers all of them; only the first is committed).
    0.6 s: a step that catches a fall shows its worth later than 0.3 s (salsa 60_01/02/05/10, first
    4 s, 128 samples, leg noise 0.1: mean time tracked per partner 2.07 s at 0.3 s, 2.70 s at 0.6 s)"""
    noise_rad: float = 0.03
    """std of the random offsets at the plan's knots (rad) on the arms, neck and head. Small on
    purpose: in 138 dimensions a 0.1 rad draw on every hinge seldom beats the unperturbed plan (1 s
    of a wave, 48 samples: at 0.1 none beat plain PD's cost of 1.53; at 0.03 the search reached 0.98)"""
    leg_and_trunk_noise_rad: float = 0.1
    """the same on the hips, knees, ankles, toes and spine, which keep the balance: braking or
    leaning takes offsets there of a tenth of a radian that 0.03 rad seldom finds (salsa 60_01's
    follower runs on at 0.4 m/s where the reference stops, and falls after 1.1 s)"""
    carry: float = 0.7
    """share of the last knot of the parent's plan that its shifted plan ends with"""
    torque_feedforward: float = 1.0
    """share of the torques the reference takes on its feet (``reaction.sim.inverse_dynamics``)
    fed forward into the targets as tau / kp: a PD holding a load makes its torque only after
    sagging away from its target (a crouched knee by 0.05 rad; 0.003 with it). With the velocity
    feed-forward, open-loop PD alone follows high_five and wave_and_wave_back to their ends (2.0-2.4
    s without), and the search at 128 rollouts tracks 12 of 16 built-in partner attempts to the end
    (8 without), G-MPJPE 50-75 mm where both partners reach it; on the salsa 4-s test (flat feet)
    2.80 s against 2.91 without, within seed noise"""
    velocity_feedforward: float = 1.0
    """share of the reference joint velocity fed forward into the targets: the PD's damping pulls
    against any motion (torque kp (target - q) - kd qd), so a hinge swinging at the reference speed
    lags kd / kp (0.1 s) behind its target; targets ref + share * kd / kp * ref velocity make the
    damping act on the velocity error instead. Alone it changed little (2.84 s on the salsa 4-s
    test against 2.87, 8 against 9 of 16 built-in partner attempts to the end); with the torque
    feed-forward, the PD produces the reference's torques on the reference state"""
    seed: Annotated[int, tyro.conf.Suppress] = 0
    """`physreaction track --seed`"""
    # Tracking cost per humanoid and control step; errors as in the RL tracker's reward terms.
    position_weight: float = 10.0
    """per m^2 of the mean squared body position error"""
    relative_position_weight: float = 0.0
    """per m^2 of the mean squared error of the body positions relative to the pelvis (world axes):
    the pose without where it is, so that a humanoid lagging behind a fast walk is not pulled to
    lunge after it by position_weight alone"""
    rotation_weight: float = 1.0
    """per rad^2 of the mean squared body rotation angle"""
    root_height_weight: float = 20.0
    """per m^2 of pelvis height error: a falling humanoid costs early"""
    root_rotation_weight: float = 2.0
    """per rad^2 of pelvis rotation angle"""
    joint_velocity_weight: float = 0.005
    """per (rad/s)^2 of the mean squared hinge velocity error"""
    effort_weight: float = 0.1
    """per rad^2 of the mean squared offset of the PD targets from the reference"""
    capture_point_weight: float = 0.0
    """per m^2 of the horizontal distance between the simulated and the reference capture points
    (c + v / omega, centre of mass c and its velocity v, omega = sqrt(g / c_z): where a
    humanoid would have to step to stop; Pratt et al. 2006): it tells a humanoid falling over its
    stance foot from one merely off its path before its positions do. Off: on the salsa 4-s test it
    kept partners up 2.82 s at 10 and 2.65 s at 50 against 2.86 s without (seeds 0 and 1)"""
    sole_weight: float = 0.0
    """per m^2 of the mean squared height error of the foot boxes' sole corners (ankle and toe,
    four each): a foot standing on its heel, toes 3 cm up where the reference stands flat, costs
    next to nothing in body positions and rotations (24 bodies share them) but leaves a support
    polygon of one edge (salsa 60_02's lead, 0.7-1.4 s in: toes 3-9 cm up, on one heel, fallen at 1.45 s).
    Off: on the salsa 4-s test it kept partners up 2.94 s at 100 and 2.86 s at 300 against 3.02 s
    without (seed 0, the first planted-feet conversion)"""
    foot_placement_gain: float = 0.0
    """m of swing-foot displacement per m of the pelvis's capture-point error (simulated minus
    reference, horizontal: position plus velocity over sqrt(g / height)) of each kept state, turned
    into hip offsets for its perturbed children by the swing leg's Jacobian while the reference foot
    swings: a humanoid drifting ahead of its reference steps further ahead to catch itself, as
    SIMBICON's swing-hip feedback does (Yin et al. 2007). Off: on the salsa 4-s test it kept
    partners up 2.76 s at 0.5 and 2.92 s at 1.0 against 2.88 s without (seeds 0 and 1)"""
    backtrack_windows: int = 0
    """on a failure (every kept state has a partner farther than ``failure_distance_m`` from its
    reference), the search goes back this many windows and searches again with new draws, as
    later SAMCON work does; 0: never"""
    max_backtracks: int = 3
    """searches again per failure before the partner is given up (then followed without backtracking)"""
    failure_distance_m: float = 0.3
    """mean body distance (m) to the reference that counts as a failure for backtracking"""
    partner_cost_saturation: float = 10.0
    """samples are ranked by the sum over partners of s * (1 - exp(-cost / s)), s this value and
    cost a partner's over the sample's horizon: nearly the plain sum while both partners track (costs
    below 1), but a fallen partner's cost (high_five's actor: 15 after 0.5 s, hundreds later)
    saturates and the other's decides. Ranked by the plain sum, the other partner's offsets drift
    at random (high_five, 128 samples: its reactor stays up to the end, 4.5 s, against 2.4 s);
    ranked by the product of the costs, wave_and_wave_back lost its end."""

    def validate(self) -> None:
        if min(self.samples, self.elites, self.window_steps, self.horizon_windows) < 1:
            raise ValueError(
                f"samples, elites, window steps and horizon windows must be at least 1, got {self.samples}, {self.elites}, {self.window_steps}, {self.horizon_windows}"
            )
        if self.elites > self.samples:
            raise ValueError(f"elites ({self.elites}) cannot exceed samples ({self.samples})")
        if min(self.noise_rad, self.leg_and_trunk_noise_rad) < 0 or not 0.0 <= self.carry <= 1.0:
            raise ValueError(
                f"noise must be >= 0 and carry within [0, 1], got {self.noise_rad}, {self.leg_and_trunk_noise_rad}, {self.carry}"
            )
        if self.backtrack_windows < 0 or self.max_backtracks < 0 or not self.failure_distance_m > 0:
            raise ValueError(
                f"backtrack windows and max backtracks must be >= 0 and the failure distance positive, got {self.backtrack_windows}, {self.max_backtracks}, {self.failure_distance_m}"
            )
        if self.foot_placement_gain < 0:
            raise ValueError(f"foot placement gain must be >= 0, got {self.foot_placement_gain}")
        if self.partner_cost_saturation <= 0:
            raise ValueError(f"partner cost saturation must be positive, got {self.partner_cost_saturation}")


@dataclass
class SamplingResult:
    """The tracked motion of one clip: the replay of the chosen PD targets from the first state."""

    pd_targets: np.ndarray  # (T - 1, H, D) rad: the targets applied from frame t to t + 1
    physics: np.ndarray  # (T, nstate) the engine's physics state at every frame (MujocoRollout, SimulationRollout)
    joint_torque: np.ndarray  # (T - 1, H, D) N*m, the PD torque at the end of each control step
    contact_forces: ContactForces  # (T - 1, H, 24, 3) N on each body, each control step's last substep
    cost: np.ndarray  # (T - 1,) tracking cost of each step (both partners)
    rollout_clip: InteractionClip  # the simulated motion in the canonical format
    rollouts: int  # simulated control steps of the search, all samples
    wall_s: float
    backtracks: int = 0  # times the search went back (``backtrack_windows``)


FOOT_PLACEMENT_MAX_RAD = 0.3
"""largest hip hinge offset the foot placement feedback gives (rad)"""
SWING_SPEED_M_S = (0.15, 0.45)
"""reference ankle speeds (m/s, horizontal) between which the foot placement fades in: a planted
foot's ankle moves at a few cm/s in mocap, a swinging one at 0.5-2 m/s"""

GPU_WORLDS_PER_BATCH = 4096
"""worlds a GPU batch of searches fills by default: a small batch leaves the card latency-bound
(on an H200 the paired simulation stepped 1024 worlds at 38,000 pair steps/s, 4096 at 58,000;
benchmarks/results/h200_reaction_speed.json)"""


def default_clips_at_once(device: str, samples: int) -> int:
    """Searches stepped together by default: one on the CPU (MuJoCo's C library gains nothing from
    batching), enough for ``GPU_WORLDS_PER_BATCH`` worlds elsewhere."""
    return 1 if device == "cpu" else max(1, GPU_WORLDS_PER_BATCH // samples)


@dataclass
class _Search:
    """One attempt's search in progress (``SamplingTracker.track_many``)."""

    index: int  # into the attempts
    clip: InteractionClip
    rng: np.random.Generator  # draws its perturbations
    base_targets: np.ndarray  # (T, H, D) rad: reference angles plus feed-forward
    first: WorldState  # the clip's first state, where the replay starts
    elites: WorldState  # (E,) kept end states of the last window (1 before the first)
    elite_plans: np.ndarray  # (E, K, H, D) their plans' knots
    given_up: np.ndarray  # (H,) partners followed without backtracking from now on
    start_time: float
    # Per window: each elite's parent index and its window's targets (for tracing back), and
    # the elites and plans the window's search started from (for going back).
    history: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    starts: list[tuple[WorldState, np.ndarray]] = field(default_factory=list)
    frame: int = 0
    furthest_frame: int = 0
    rollouts: int = 0
    backtracks: int = 0
    retries: int = 0
    last_failure_window: int = -1

    @property
    def last(self) -> int:
        return self.clip.num_frames - 1


class SamplingTracker:
    """Tracks two-person clips by sampling PD targets (see the module docstring)."""

    def __init__(
        self,
        config: SamplingTrackerConfig = SamplingTrackerConfig(),
        sim: SimConfig | None = None,
        threads: int | None = None,
        device: str = "cpu",
        engine: Literal["mujoco", "simulation"] | None = None,
        clips_at_once: int = 1,
    ):
        """``engine``: "mujoco" (MuJoCo's C library on ``threads`` CPU threads, the default on the
        CPU) or "simulation" (one world per sample of the batched MuJoCo-Warp simulation on
        ``device``, the default elsewhere: thousands of samples per window on a GPU).
        ``clips_at_once``: searches ``track_many`` steps together; the simulation engine holds
        ``samples * clips_at_once`` worlds. A GPU steps a few thousand worlds in about the time
        of a few hundred, so several clips at once give clips per minute where more samples on
        one clip would not."""
        config.validate()
        if clips_at_once < 1:
            raise ValueError(f"clips at once must be at least 1, got {clips_at_once}")
        self.clips_at_once = clips_at_once
        # Seconds spent so far in drawing the plans, in the rollouts (the simulation, with its
        # copies to the host on the CPU engine), in scoring them and in committing the kept
        # windows: where a window's time goes; and per search, in starting it (feed-forward by
        # inverse dynamics, first state) and in the replay that makes its demonstration.
        self.time_split = {"sample_s": 0.0, "rollout_s": 0.0, "cost_s": 0.0, "commit_s": 0.0, "start_s": 0.0, "replay_s": 0.0}
        self.config = config
        self.sim_config = dataclasses.replace(sim or SimConfig(num_worlds=1, cpu_solver="mujoco"), device=device)
        engine = engine or ("mujoco" if device == "cpu" else "simulation")
        if engine == "mujoco":
            if device != "cpu":
                raise ValueError(f"the MuJoCo C engine runs on the CPU, not on {device!r}: use engine='simulation'")
            self.engine = MujocoRollout(self.sim_config, threads=threads)
        elif engine == "simulation":
            self.engine = SimulationRollout(self.sim_config, worlds=config.samples * clips_at_once)
        else:
            raise ValueError(f"engine must be 'mujoco' or 'simulation', got {engine!r}")
        self.engine_name = engine
        self._mujoco_model: MujocoRollout | None = None  # see _inverse_dynamics_engine
        # Rollouts are scored where they ran: on the simulation's device, or the CPU for MuJoCo C.
        self.scoring_device = self.engine.device if engine == "simulation" else torch.device("cpu")
        self.kinematics = [HumanoidKinematics(h, device=self.scoring_device, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)]
        geometry = [collision_points_b(h, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)]
        self._points_b = torch.stack([p for p, _ in geometry])
        self._radius_b = torch.stack([r for _, r in geometry])
        mass_properties = [body_mass_properties(h, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)]
        self._body_masses = torch.stack([m for m, _ in mass_properties]).to(self.scoring_device)  # (H, 24) kg
        self._body_com_b = torch.stack([c for _, c in mass_properties]).to(self.scoring_device)  # (H, 24, 3) m
        self._sole_corners_b = torch.stack([sole_corners_b(h, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)]).to(self.scoring_device)  # (H, 4, 4, 3)
        self._noise_std_rad = np.full(sk.NUM_DOFS, config.noise_rad)  # (D,)
        for body in LEG_AND_TRUNK_BODIES:
            self._noise_std_rad[sk.dof_slice(body)] = config.leg_and_trunk_noise_rad

    def close(self) -> None:
        self.engine.close()
        if self._mujoco_model is not None:
            self._mujoco_model.close()

    def _inverse_dynamics_engine(self) -> MujocoRollout:
        """The MuJoCo C model of the paired world for inverse dynamics: the engine itself where
        it is one, else one built for it once."""
        if isinstance(self.engine, MujocoRollout):
            return self.engine
        if self._mujoco_model is None:
            self._mujoco_model = MujocoRollout(dataclasses.replace(self.sim_config, device="cpu"), threads=1)
        return self._mujoco_model

    # ------------------------------------------------------------------------------------------
    def first_state(self, clip: InteractionClip) -> WorldState:
        """The clip's first reference state, lifted out of the ground where mocap noise sinks it."""
        body_pos = torch.from_numpy(clip.body_pos_w[:, 0]).double()
        body_quat = torch.from_numpy(clip.body_quat_w[:, 0]).double()
        lowest = lowest_point_z(body_pos, body_quat, self._points_b, self._radius_b).numpy()  # (H,)
        root_pos = clip.root_pos_w[:, 0].astype(np.float64).copy()
        root_pos[:, 2] += np.clip(-lowest, 0.0, None)
        return self.engine.initial_state(
            root_pos, clip.root_quat_w[:, 0], clip.joint_angles[:, 0],
            clip.body_lin_vel_w[:, 0, 0], clip.body_ang_vel_w[:, 0, 0], clip.joint_velocities[:, 0],
        )  # fmt: skip

    def body_states(self, physics: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Body positions (..., H, 24, 3), rotations (..., H, 24, 4) and hinge velocities (..., H, 69) of states (..., nstate), on the CPU."""
        return tuple(t.cpu() for t in self._body_states(physics))

    def _body_states(self, physics: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``body_states`` on the scoring device, of host states or of the simulation engine's
        states on its device (``SimulationRollout.rollout_on_device``)."""
        if isinstance(physics, torch.Tensor):
            root_pos, root_quat, joint_angles, joint_vel = self.engine.pose(physics)
        else:
            c = self.engine.coordinates(physics)
            root_pos, root_quat, joint_angles, joint_vel = (
                torch.from_numpy(np.ascontiguousarray(a)).to(self.scoring_device) for a in (c.root_pos_w, c.root_quat_w, c.joint_angles, c.joint_velocities)
            )
        positions, rotations = [], []
        for h, kinematics in enumerate(self.kinematics):
            pos, quat = kinematics.forward(root_pos[..., h, :], root_quat[..., h, :], joint_angles[..., h, :])
            positions.append(pos)
            rotations.append(quat)
        return torch.stack(positions, -3), torch.stack(rotations, -3), joint_vel

    def step_cost(self, physics: np.ndarray, offsets: np.ndarray, clip: InteractionClip, frames: np.ndarray) -> np.ndarray:
        """Tracking cost (..., T) of states (..., T, nstate) at clip ``frames`` (T,), reached under
        target offsets (..., T, H, D) from the reference; summed over both partners."""
        return self.partner_step_cost(physics, offsets, clip, frames).sum(-1)

    def partner_step_cost(
        self, physics: np.ndarray, offsets: np.ndarray, clip: InteractionClip, frames: np.ndarray
    ) -> np.ndarray:
        """Tracking cost (..., T, H) of each partner (arguments as ``step_cost``)."""
        reference = [r[0, 0] for r in self._reference([clip], frames[None])]  # (T, H, ...)
        return self._partner_cost(physics, offsets, *reference, fps=clip.fps)

    @staticmethod
    def _reference(clips: Sequence[InteractionClip], frames: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reference body positions (C, 1, T, H, 24, 3), rotations (C, 1, T, H, 24, 4) and hinge
        velocities (C, 1, T, H, 69) of clips (C) at their ``frames`` (C, T); the 1 broadcasts over samples."""
        def gather(name: str) -> torch.Tensor:
            return torch.from_numpy(np.stack([np.moveaxis(getattr(clip, name)[:, f], 0, 1) for clip, f in zip(clips, frames)])).double()[:, None]

        return gather("body_pos_w"), gather("body_quat_w"), gather("joint_velocities")

    def _partner_cost(
        self, physics: np.ndarray, offsets: np.ndarray, ref_body_pos_w: torch.Tensor, ref_body_quat_w: torch.Tensor, ref_joint_vel: torch.Tensor, fps: float
    ) -> np.ndarray:
        """Tracking cost (..., T, H) of each partner of states (..., T, nstate; as ``_body_states``
        takes them) reached under target offsets (..., T, H, D), against references that broadcast
        to (..., T, H, ...); computed on the scoring device."""
        cfg = self.config
        body_pos, body_quat, joint_vel = self._body_states(physics)
        device = body_pos.device
        ref_pos, ref_quat, ref_joint_vel = (r.to(device) for r in (ref_body_pos_w, ref_body_quat_w, ref_joint_vel))
        position_error = ((body_pos - ref_pos) ** 2).sum(-1).mean(-1)  # (..., T, H)
        relative = (body_pos - body_pos[..., :1, :]) - (ref_pos - ref_pos[..., :1, :])
        relative_position_error = (relative**2).sum(-1).mean(-1)
        angle = 2.0 * torch.acos((body_quat * ref_quat).sum(-1).abs().clamp(max=1.0))  # (..., T, H, 24)
        root_height_error = (body_pos[..., 0, 2] - ref_pos[..., 0, 2]) ** 2
        velocity_error = ((joint_vel - ref_joint_vel) ** 2).mean(-1)
        effort = torch.from_numpy(offsets**2).mean(-1).to(device)
        sole_error = torch.zeros_like(effort)
        if cfg.sole_weight > 0:
            sole_error = ((self._sole_corners_z(body_pos, body_quat) - self._sole_corners_z(ref_pos, ref_quat)) ** 2).mean(-1)
        capture_point_error = torch.zeros_like(effort)
        if cfg.capture_point_weight > 0 and physics.shape[-2] >= 2:
            capture_point_error = ((self._capture_point(body_pos, body_quat, fps) - self._capture_point(ref_pos, ref_quat, fps)) ** 2).sum(-1)
        cost = (
            cfg.position_weight * position_error
            + cfg.relative_position_weight * relative_position_error
            + cfg.rotation_weight * (angle**2).mean(-1)
            + cfg.root_height_weight * root_height_error
            + cfg.root_rotation_weight * angle[..., 0] ** 2
            + cfg.joint_velocity_weight * velocity_error
            + cfg.effort_weight * effort
            + cfg.capture_point_weight * capture_point_error
            + cfg.sole_weight * sole_error
        )
        return cost.cpu().numpy()

    def _sole_corners_z(self, body_pos_w: torch.Tensor, body_quat_w: torch.Tensor) -> torch.Tensor:
        """(..., H, 16) heights (m) of the bottom corners of the four foot boxes of body poses (..., H, 24, ...)."""
        return sole_corners_z(body_pos_w, body_quat_w, self._sole_corners_b).flatten(-2)

    def _capture_point(self, body_pos_w: torch.Tensor, body_quat_w: torch.Tensor, fps: float) -> torch.Tensor:
        """(..., T, H, 2) capture points (m) of body poses (..., T, H, 24, ...) at consecutive
        control steps, the centre-of-mass velocity by differences along T (one-sided at the ends)."""
        com = center_of_mass_w(body_pos_w, body_quat_w, self._body_masses, self._body_com_b)  # (..., T, H, 3)
        velocity = torch.gradient(com, spacing=1.0 / fps, dim=-3)[0]
        omega = torch.sqrt(GRAVITY_M_S2 / com[..., 2:3].clamp(min=0.1))
        return com[..., :2] + velocity[..., :2] / omega

    def _mean_body_distance(self, physics: np.ndarray, ref_body_pos_w: torch.Tensor) -> np.ndarray:
        """Mean body distance (..., H) in m of states (..., nstate) to reference body positions broadcasting to (..., H, 24, 3)."""
        body_pos, _, _ = self.body_states(physics)
        return torch.linalg.norm(body_pos - ref_body_pos_w, dim=-1).mean(-1).numpy()

    def ranking_score(self, partner_cost: np.ndarray) -> np.ndarray:
        """(...,) score to rank samples by (lower is better) from the partners' costs (..., H)."""
        saturation = self.config.partner_cost_saturation
        return (saturation * -np.expm1(-partner_cost / saturation)).sum(-1)

    # ------------------------------------------------------------------------------------------
    def track(self, clip: InteractionClip, progress=None, seed: int | None = None) -> SamplingResult:
        """Track both partners of ``clip`` (30 fps, 2 persons) from its first frame to its last;
        ``seed`` (default: the config's) draws the perturbations, so seeds give distinct attempts."""
        [(_, result)] = self.track_many([(clip, seed)], progress)
        return result

    def track_many(
        self, attempts: Sequence[tuple[InteractionClip, int | None]], progress: Callable[[int], None] | None = None
    ) -> Iterator[tuple[int, SamplingResult]]:
        """Track (clip, seed) attempts, up to ``clips_at_once`` searches stepping together (one
        batch of rollouts per window for all of them), and yield (index into ``attempts``, result)
        as results are ready; a finished search's place goes to the next attempt at once. Finished
        searches are replayed together once ``clips_at_once`` of them wait or nothing else is left:
        a replay steps through its whole clip, one control step after the other, which on a GPU
        costs about as much for one clip as for a batch. An attempt's result does not depend on
        what it was batched or replayed with. ``progress(frames)`` counts the frames searched, all
        attempts together."""
        attempts = list(attempts)
        for clip, _ in attempts:
            self._check_clip(clip)
        waiting = deque(range(len(attempts)))
        active: list[_Search] = []
        to_replay: list[_Search] = []
        while waiting or active:
            while waiting and len(active) < self.clips_at_once:
                index = waiting.popleft()
                active.append(self._start_search(index, *attempts[index]))
            self._search_window([search for search in active if search.frame < search.last], progress)
            to_replay += [search for search in active if search.frame >= search.last]
            active = [search for search in active if search.frame < search.last]
            if to_replay and (len(to_replay) >= self.clips_at_once or not (waiting or active)):
                yield from zip((search.index for search in to_replay), self._replay(to_replay))
                to_replay = []

    def _check_clip(self, clip: InteractionClip) -> None:
        if clip.num_persons != HUMANOIDS_PER_WORLD:
            raise ValueError(f"{clip.name}: the sampling tracker tracks two-person clips, this one has {clip.num_persons}")
        if abs(clip.fps - self.sim_config.control_hz) > 1e-6:
            raise ValueError(f"{clip.name}: clip is at {clip.fps:g} fps, the controller steps at {self.sim_config.control_hz:g} Hz")
        if clip.num_frames < 2:
            raise ValueError(f"{clip.name}: a clip to track needs at least 2 frames, this one has {clip.num_frames}")

    def _start_search(self, index: int, clip: InteractionClip, seed: int | None) -> _Search:
        cfg = self.config
        start_time = time.perf_counter()
        # (T, H, D) rad: what the sampled offsets are added to, the reference angles plus the
        # feed-forward where configured.
        base_targets = np.moveaxis(clip.joint_angles, 0, 1).astype(np.float64)
        if cfg.velocity_feedforward or cfg.torque_feedforward:
            engine = self._inverse_dynamics_engine() if cfg.torque_feedforward else None
            base_targets = base_targets + reference_pd_feedforward(engine, clip, cfg.torque_feedforward, cfg.velocity_feedforward)
        first = self.first_state(clip)
        self._split("start_s", start_time)
        return _Search(
            index=index, clip=clip, rng=np.random.default_rng(cfg.seed if seed is None else seed), base_targets=base_targets,
            first=first, elites=first, elite_plans=np.zeros((1, cfg.horizon_windows + 1, HUMANOIDS_PER_WORLD, sk.NUM_DOFS)),
            given_up=np.zeros(HUMANOIDS_PER_WORLD, dtype=bool), start_time=start_time,
        )  # fmt: skip

    def _search_window(self, searches: list[_Search], progress: Callable[[int], None] | None) -> None:
        """One window of every search in ``searches`` (C of them): sample, roll out and score all
        their plans in one batch, commit each search's best first windows."""
        if not searches:
            return
        cfg = self.config
        clock = time.perf_counter()
        C, S, E, H, D = len(searches), cfg.samples, cfg.elites, HUMANOIDS_PER_WORLD, sk.NUM_DOFS
        for search in searches:
            search.starts.append((search.elites, search.elite_plans))
        frame = np.array([search.frame for search in searches])
        last = np.array([search.last for search in searches])
        steps = np.minimum(cfg.window_steps, last - frame)  # (C,) committed this window
        horizons = np.minimum(cfg.window_steps * cfg.horizon_windows, last - frame)  # (C,) scored
        horizon = int(horizons.max())
        # (C, horizon) clip frames the steps aim at: a search nearer its clip's end than the
        # longest horizon holds its last frame, and those steps are left out of its cost.
        target_frames = np.minimum(frame[:, None] + 1 + np.arange(horizon), last[:, None])
        in_clip = np.arange(horizon)[None] < horizons[:, None]  # (C, horizon)
        parents = np.arange(S)[None] % np.array([len(search.elites) for search in searches])[:, None]  # (C, S)
        # Each search draws from its own generator, so batching never changes its draws.
        plans = np.stack([
            self._sample_plans(search.rng, search.elite_plans[parents[c]], unperturbed=np.arange(S) < len(search.elites))
            for c, search in enumerate(searches)
        ])  # fmt: skip  # (C, S, K, H, D)
        offsets = self._plan_offsets(plans.reshape(C * S, *plans.shape[2:]), horizon).reshape(C, S, horizon, H, D)
        base = np.stack([search.base_targets[target_frames[c]] for c, search in enumerate(searches)])  # (C, horizon, H, D)
        start = WorldState.concatenate([search.elites.take(parents[c]) for c, search in enumerate(searches)])
        if cfg.foot_placement_gain > 0:
            offsets = offsets + self._foot_placement_offsets(searches, start, target_frames, in_clip, parents)
        targets = base[:, None] + offsets  # (C, S, horizon, H, D)
        clock = self._split("sample_s", clock)
        on_device = self.engine_name == "simulation"
        if on_device:  # scored where they are: no host copy of C x S x horizon states
            states, warmstart = self.engine.rollout_on_device(start, targets.reshape(C * S, horizon, H, D), warmstart_after=min(cfg.window_steps, horizon))
            if states.is_cuda:  # for an honest time split; the scoring waits for these states anyway
                torch.cuda.synchronize(states.device)
        else:
            states = self.engine.rollout(start, targets.reshape(C * S, horizon, H, D))
        clock = self._split("rollout_s", clock)
        reference = self._reference([search.clip for search in searches], target_frames)
        cost_per_step = self._partner_cost(states.reshape(C, S, horizon, -1), offsets, *reference, fps=searches[0].clip.fps)  # (C, S, horizon, H)
        partner_cost = (cost_per_step * in_clip[:, None, :, None]).sum(-2)  # (C, S, H)
        keep = np.argsort(self.ranking_score(partner_cost), axis=-1, kind="stable")[:, :E]  # (C, E)
        clock = self._split("cost_s", clock)
        parent_keep = np.take_along_axis(parents, keep, -1)
        plan_keep = plans[np.arange(C)[:, None], keep]  # (C, E, K, H, D)
        most_steps = int(steps.max())
        window_targets = targets[np.arange(C)[:, None], keep, :most_steps]  # (C, E, most_steps, H, D): the kept plans' first window
        # A search with fewer steps than the others is in its clip's last window: its end state's
        # warm start (after the longest window) is never stepped from again.
        end_step = np.repeat(steps, E) - 1  # (C * E,)
        if on_device:
            # The rollout passed through every kept window's end: its states and warm starts there.
            rows = torch.from_numpy((np.arange(C)[:, None] * S + keep).reshape(-1)).to(states.device)
            ends = WorldState(states[rows, torch.from_numpy(end_step).to(states.device)].cpu().numpy(), warmstart[rows].cpu().numpy())
        else:
            # MuJoCo's rollout returns no warm starts: the kept windows are stepped once more.
            start = WorldState.concatenate([search.elites.take(parent_keep[c]) for c, search in enumerate(searches)])
            end, physics, _ = self.engine.advance(start, window_targets.reshape(C * E, most_steps, H, D))
            ends = WorldState(physics[np.arange(C * E), end_step], end.warmstart)
        self._split("commit_s", clock)
        if cfg.backtrack_windows > 0:
            reference_pos = torch.from_numpy(np.stack([search.clip.body_pos_w[:, f] for search, f in zip(searches, frame + steps)])).double()
            distance = self._mean_body_distance(ends.physics.reshape(C, E, -1), reference_pos[:, None]).min(1)  # (C, H)
        for c, search in enumerate(searches):  # bookkeeping only: the window's numbers are batched above
            search.rollouts += S * int(horizons[c])
            search.elites = ends.take(np.arange(c * E, (c + 1) * E))
            search.elite_plans = plan_keep[c]
            search.history.append((parent_keep[c], window_targets[c, :, : steps[c]]))
            search.frame += int(steps[c])
            if cfg.backtrack_windows > 0:
                self._maybe_backtrack(search, distance[c])
            if progress is not None and search.frame > search.furthest_frame:
                progress(search.frame - search.furthest_frame)
            search.furthest_frame = max(search.furthest_frame, search.frame)

    def _foot_placement_offsets(
        self, searches: list[_Search], start: WorldState, target_frames: np.ndarray, in_clip: np.ndarray, parents: np.ndarray
    ) -> np.ndarray:
        """(C, S, horizon, H, D) hip offsets that move each swinging foot by ``foot_placement_gain``
        times its humanoid's capture-point error in the start state of each sample (``start``,
        C * S states); zero on every parent's unperturbed child, which keeps its plan as it was."""
        cfg = self.config
        C, S = parents.shape
        H, D, horizon = HUMANOIDS_PER_WORLD, sk.NUM_DOFS, target_frames.shape[1]
        frame = np.array([search.frame for search in searches])
        clips = [search.clip for search in searches]
        ref_root_pos = np.stack([clip.root_pos_w[:, f] for clip, f in zip(clips, frame)])  # (C, H, 3)
        ref_root_vel = np.stack([clip.body_lin_vel_w[:, f, 0] for clip, f in zip(clips, frame)])
        c = self.engine.coordinates(start.physics)
        root_pos = c.root_pos_w.reshape(C, S, H, 3)
        root_vel = c.root_lin_vel_w.reshape(C, S, H, 3)
        omega = np.sqrt(GRAVITY_M_S2 / np.clip(ref_root_pos[..., 2], 0.1, None))[:, None, :, None]  # (C, 1, H, 1)
        capture_error = (root_pos - ref_root_pos[:, None]) + (root_vel - ref_root_vel[:, None]) / omega
        foot_shift = cfg.foot_placement_gain * capture_error[..., :2]  # (C, S, H, 2) m, horizontal
        # Horizontal ankle motion per radian of each hip hinge at the reference pose, by differences.
        ref_pose = [
            torch.from_numpy(np.stack([getattr(clip, name)[:, f] for clip, f in zip(clips, frame)])).double()
            for name in ("root_pos_w", "root_quat_w", "joint_angles")
        ]  # (C, H, ...)
        hips = [sk.dof_slice(name) for name in ("L_Hip", "R_Hip")]
        ankles = [sk.body_index(name) for name in ("L_Ankle", "R_Ankle")]
        step_rad = 1e-3
        moves = torch.zeros(7, D, dtype=torch.float64, device=self.scoring_device)  # none, then each of the 6 hip hinges
        moves[1 + np.arange(6), np.r_[hips[0], hips[1]]] = step_rad
        jacobian = np.zeros((C, H, 2, 2, 3))  # (C, H, foot, xy, hinge)
        for h, kinematics in enumerate(self.kinematics):
            perturbed = ref_pose[2][:, h, None].to(self.scoring_device) + moves  # (C, 7, D)
            root_pos_h = ref_pose[0][:, h, None].expand(C, 7, 3).to(self.scoring_device)
            root_quat_h = ref_pose[1][:, h, None].expand(C, 7, 4).to(self.scoring_device)
            body_pos, _ = kinematics.forward(root_pos_h, root_quat_h, perturbed)
            for foot in range(2):
                ankle = body_pos[:, :, ankles[foot], :2].cpu().numpy()  # (C, 7, 2)
                moved = ankle[:, 1 + 3 * foot : 4 + 3 * foot]  # (C, 3, 2)
                jacobian[:, h, foot] = np.moveaxis((moved - ankle[:, :1]) / step_rad, 1, 2)
        # Damped least squares: the smallest hinge change that moves the foot by the shift.
        damping_m2 = 1e-3
        jjt = jacobian @ np.swapaxes(jacobian, -1, -2) + damping_m2 * np.eye(2)  # (C, H, foot, 2, 2)
        solve = np.swapaxes(jacobian, -1, -2) @ np.linalg.inv(jjt)  # (C, H, foot, 3, 2)
        hinge_shift = np.einsum("chfkx,cshx->cshfk", solve, foot_shift)  # (C, S, H, foot, 3)
        hinge_shift = np.clip(hinge_shift, -FOOT_PLACEMENT_MAX_RAD, FOOT_PLACEMENT_MAX_RAD)
        # A foot swings where its reference ankle moves; the offset fades in and out with that speed.
        ankle_speed = np.stack([
            np.linalg.norm(clip.body_lin_vel_w[:, f][:, :, ankles, :2], axis=-1) for clip, f in zip(clips, target_frames)
        ])  # fmt: skip  # (C, H, horizon, foot)
        swing = np.clip((ankle_speed - SWING_SPEED_M_S[0]) / (SWING_SPEED_M_S[1] - SWING_SPEED_M_S[0]), 0.0, 1.0)
        swing = np.moveaxis(swing, 2, 1) * in_clip[:, :, None, None]  # (C, horizon, H, foot)
        offsets = np.zeros((C, S, horizon, H, D))
        for foot, hip in enumerate(hips):
            offsets[..., hip] = swing[:, None, :, :, foot, None] * hinge_shift[:, :, None, :, foot]
        unperturbed = np.arange(S)[None] < np.array([len(search.elites) for search in searches])[:, None]  # (C, S)
        offsets[unperturbed] = 0.0
        return offsets

    def _split(self, part: str, since: float) -> float:
        now = time.perf_counter()
        self.time_split[part] += now - since
        return now

    def _maybe_backtrack(self, search: _Search, elite_distance: np.ndarray) -> None:
        """On a failure (every kept state has a partner off its reference), go back
        ``backtrack_windows`` windows and search again with new draws (later SAMCON work)."""
        cfg = self.config
        window = len(search.history) - 1
        if window > search.last_failure_window + cfg.backtrack_windows:
            search.retries = 0  # past the last trouble spot: a new failure gets its own retries
        failed = (elite_distance > cfg.failure_distance_m) & ~search.given_up  # (H,)
        if failed.any() and search.retries < cfg.max_backtracks:
            search.retries, search.backtracks, search.last_failure_window = search.retries + 1, search.backtracks + 1, window
            back_to = max(0, window + 1 - cfg.backtrack_windows)
            search.elites, search.elite_plans = search.starts[back_to]
            del search.history[back_to:], search.starts[back_to:]
            search.frame = back_to * cfg.window_steps
            return
        search.given_up |= failed

    def _replay(self, searches: list[_Search]) -> list[SamplingResult]:
        """Trace every search's best final elite back to the first frame and replay its targets
        from the clip's first state, all in one batch: the replay is the demonstration (exact:
        warm starts are carried)."""
        clock = time.perf_counter()
        pd_targets = []
        for search in searches:
            chosen = 0  # elites are sorted by their last window's score
            windows = []
            for parent_of, window_targets in reversed(search.history):
                windows.append(window_targets[chosen])
                chosen = parent_of[chosen]
            pd_targets.append(np.concatenate(windows[::-1], axis=0))  # (T - 1, H, D)
        longest = max(len(targets) for targets in pd_targets)
        padded = np.stack([np.concatenate([t, np.repeat(t[-1:], longest - len(t), axis=0)]) for t in pd_targets])
        _, physics, torques, forces = self.engine.advance(WorldState.concatenate([search.first for search in searches]), padded, contact_forces=True)
        results = []
        for c, (search, targets) in enumerate(zip(searches, pd_targets)):
            steps = len(targets)
            clip_physics = np.concatenate([search.first.physics, physics[c, :steps]], axis=0)
            cost = self.step_cost(clip_physics[1:], targets - search.base_targets[1:], search.clip, np.arange(1, search.clip.num_frames))
            results.append(SamplingResult(
                pd_targets=targets, physics=clip_physics, joint_torque=torques[c, :steps],
                contact_forces=ContactForces(forces.partner_force_w[c, :steps], forces.ground_force_w[c, :steps]),
                cost=cost, rollout_clip=self.rollout_clip(clip_physics, search.clip), rollouts=search.rollouts,
                wall_s=time.perf_counter() - search.start_time, backtracks=search.backtracks,
            ))  # fmt: skip
        self._split("replay_s", clock)
        return results

    def _sample_plans(self, rng: np.random.Generator, parent_plans: np.ndarray, unperturbed: np.ndarray) -> np.ndarray:
        """(B, K, H, D) knots of target offsets at the window boundaries of the horizon: the
        parent's plan shifted by the window it committed (its last knot carried, decayed), plus
        noise on every knot after the first; rows where ``unperturbed`` keep the shifted plan."""
        cfg = self.config
        shifted = np.concatenate([parent_plans[:, 1:], cfg.carry * parent_plans[:, -1:]], axis=1)
        noise = rng.normal(0.0, 1.0, size=shifted.shape) * self._noise_std_rad  # (B, K, H, D) * (D,)
        noise[:, 0] = 0.0  # the first knot is where the parent's committed window ended
        noise[unperturbed] = 0.0
        return shifted + noise

    def _plan_offsets(self, plans: np.ndarray, steps: int) -> np.ndarray:
        """(B, steps, H, D) offsets blended linearly between the knots (one per window_steps)."""
        position = np.arange(1, steps + 1) / self.config.window_steps  # in windows since the first knot
        lower = np.minimum(np.floor(position).astype(int), plans.shape[1] - 2)
        blend = (position - lower)[None, :, None, None]
        return plans[:, lower] * (1.0 - blend) + plans[:, lower + 1] * blend

    def rollout_clip(self, physics: np.ndarray, clip: InteractionClip) -> InteractionClip:
        """The simulated motion (T frames) as a canonical clip."""
        c = self.engine.coordinates(physics)
        return InteractionClip.from_joint_angles(
            np.moveaxis(c.root_pos_w, 0, 1), np.moveaxis(c.root_quat_w, 0, 1), np.moveaxis(c.joint_angles, 0, 1),
            fps=clip.fps, name=f"{clip.name}_tracked",
            metadata={"source_format": "rollout", "reference": clip.name, "tracker": "sampling", "roles": clip.metadata.get("roles", ["actor", "reactor"])},
            humanoid=(self.sim_config.actor, self.sim_config.reactor),
        )  # fmt: skip
