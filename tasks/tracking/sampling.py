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

Shapes: T frames of the clip, H = 2 persons, D = 69 hinges, B rollouts per window, E elites.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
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


class SamplingTracker:
    """Tracks two-person clips by sampling PD targets (see the module docstring)."""

    def __init__(
        self,
        config: SamplingTrackerConfig = SamplingTrackerConfig(),
        sim: SimConfig | None = None,
        threads: int | None = None,
        device: str = "cpu",
        engine: Literal["mujoco", "simulation"] | None = None,
    ):
        """``engine``: "mujoco" (MuJoCo's C library on ``threads`` CPU threads, the default on the
        CPU) or "simulation" (one world per sample of the batched MuJoCo-Warp simulation on
        ``device``, the default elsewhere: thousands of samples per window on a GPU)."""
        config.validate()
        self.config = config
        self.sim_config = dataclasses.replace(sim or SimConfig(num_worlds=1, cpu_solver="mujoco"), device=device)
        engine = engine or ("mujoco" if device == "cpu" else "simulation")
        if engine == "mujoco":
            if device != "cpu":
                raise ValueError(f"the MuJoCo C engine runs on the CPU, not on {device!r}: use engine='simulation'")
            self.engine = MujocoRollout(self.sim_config, threads=threads)
        elif engine == "simulation":
            self.engine = SimulationRollout(self.sim_config, worlds=config.samples)
        else:
            raise ValueError(f"engine must be 'mujoco' or 'simulation', got {engine!r}")
        self.engine_name = engine
        self._mujoco_model: MujocoRollout | None = None  # see _inverse_dynamics_engine
        self.kinematics = [HumanoidKinematics(h, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)]
        geometry = [collision_points_b(h, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)]
        self._points_b = torch.stack([p for p, _ in geometry])
        self._radius_b = torch.stack([r for _, r in geometry])
        mass_properties = [body_mass_properties(h, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)]
        self._body_masses = torch.stack([m for m, _ in mass_properties])  # (H, 24) kg
        self._body_com_b = torch.stack([c for _, c in mass_properties])  # (H, 24, 3) m
        self._sole_corners_b = torch.stack([sole_corners_b(h, dtype=torch.float64) for h in (self.sim_config.actor, self.sim_config.reactor)])  # (H, 4, 4, 3)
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
        """Body positions (..., H, 24, 3), rotations (..., H, 24, 4) and hinge velocities (..., H, 69) of states (..., nstate)."""
        c = self.engine.coordinates(physics)
        positions, rotations = [], []
        for h, kinematics in enumerate(self.kinematics):
            pos, quat = kinematics.forward(
                torch.from_numpy(c.root_pos_w[..., h, :]), torch.from_numpy(np.ascontiguousarray(c.root_quat_w[..., h, :])), torch.from_numpy(c.joint_angles[..., h, :])
            )
            positions.append(pos)
            rotations.append(quat)
        return torch.stack(positions, -3), torch.stack(rotations, -3), torch.from_numpy(c.joint_velocities)

    def step_cost(self, physics: np.ndarray, offsets: np.ndarray, clip: InteractionClip, frames: np.ndarray) -> np.ndarray:
        """Tracking cost (..., T) of states (..., T, nstate) at clip ``frames`` (T,), reached under
        target offsets (..., T, H, D) from the reference; summed over both partners."""
        return self.partner_step_cost(physics, offsets, clip, frames).sum(-1)

    def partner_step_cost(
        self, physics: np.ndarray, offsets: np.ndarray, clip: InteractionClip, frames: np.ndarray
    ) -> np.ndarray:
        """Tracking cost (..., T, H) of each partner (arguments as ``step_cost``)."""
        cfg = self.config
        body_pos, body_quat, joint_vel = self.body_states(physics)
        ref_pos = torch.from_numpy(np.moveaxis(clip.body_pos_w[:, frames], 0, 1)).double()  # (T, H, 24, 3)
        ref_quat = torch.from_numpy(np.moveaxis(clip.body_quat_w[:, frames], 0, 1)).double()
        ref_joint_vel = torch.from_numpy(np.moveaxis(clip.joint_velocities[:, frames], 0, 1)).double()
        position_error = ((body_pos - ref_pos) ** 2).sum(-1).mean(-1)  # (..., T, H)
        relative = (body_pos - body_pos[..., :1, :]) - (ref_pos - ref_pos[..., :1, :])
        relative_position_error = (relative**2).sum(-1).mean(-1)
        angle = 2.0 * torch.acos((body_quat * ref_quat).sum(-1).abs().clamp(max=1.0))  # (..., T, H, 24)
        root_height_error = (body_pos[..., 0, 2] - ref_pos[..., 0, 2]) ** 2
        velocity_error = ((joint_vel - ref_joint_vel) ** 2).mean(-1)
        effort = torch.from_numpy(offsets**2).mean(-1)
        sole_error = torch.zeros_like(effort)
        if cfg.sole_weight > 0:
            sole_error = ((self._sole_corners_z(body_pos, body_quat) - self._sole_corners_z(ref_pos, ref_quat)) ** 2).mean(-1)
        capture_point_error = torch.zeros_like(effort)
        if cfg.capture_point_weight > 0 and len(frames) >= 2:
            capture_point_error = ((self._capture_point(body_pos, body_quat, clip.fps) - self._capture_point(ref_pos, ref_quat, clip.fps)) ** 2).sum(-1)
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
        return cost.numpy()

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

    def body_distance(self, physics: np.ndarray, clip: InteractionClip, frame: int) -> np.ndarray:
        """Mean body distance (..., H) in m of states (..., nstate) to the clip's reference at ``frame``."""
        body_pos, _, _ = self.body_states(physics)
        ref_pos = torch.from_numpy(clip.body_pos_w[:, frame]).double()  # (H, 24, 3)
        return torch.linalg.norm(body_pos - ref_pos, dim=-1).mean(-1).numpy()

    def ranking_score(self, partner_cost: np.ndarray) -> np.ndarray:
        """(...,) score to rank samples by (lower is better) from the partners' costs (..., H)."""
        saturation = self.config.partner_cost_saturation
        return (saturation * -np.expm1(-partner_cost / saturation)).sum(-1)

    # ------------------------------------------------------------------------------------------
    def track(self, clip: InteractionClip, progress=None, seed: int | None = None) -> SamplingResult:
        """Track both partners of ``clip`` (30 fps, 2 persons) from its first frame to its last;
        ``seed`` (default: the config's) draws the perturbations, so seeds give distinct attempts."""
        if clip.num_persons != HUMANOIDS_PER_WORLD:
            raise ValueError(f"{clip.name}: the sampling tracker tracks two-person clips, this one has {clip.num_persons}")
        if abs(clip.fps - self.sim_config.control_hz) > 1e-6:
            raise ValueError(f"{clip.name}: clip is at {clip.fps:g} fps, the controller steps at {self.sim_config.control_hz:g} Hz")
        cfg = self.config
        start_time = time.perf_counter()
        rng = np.random.default_rng(cfg.seed if seed is None else seed)
        H, D = HUMANOIDS_PER_WORLD, sk.NUM_DOFS
        # (T, H, D) rad: what the sampled offsets are added to, the reference angles plus the
        # feed-forward where configured.
        base_targets = np.moveaxis(clip.joint_angles, 0, 1).astype(np.float64)
        if cfg.velocity_feedforward or cfg.torque_feedforward:
            engine = self._inverse_dynamics_engine() if cfg.torque_feedforward else None
            base_targets = base_targets + reference_pd_feedforward(engine, clip, cfg.torque_feedforward, cfg.velocity_feedforward)
        first = self.first_state(clip)
        elites = first
        knots_per_plan = cfg.horizon_windows + 1
        elite_plans = np.zeros((1, knots_per_plan, H, D))  # target offsets at window boundaries
        # Per window: each elite's parent index and its window's targets (for tracing back), and
        # the elites and plans the window's search started from (for going back).
        history: list[tuple[np.ndarray, np.ndarray]] = []
        starts: list[tuple[WorldState, np.ndarray]] = []
        rollouts = backtracks = retries = 0
        last_failure_window = -1
        given_up = np.zeros(H, dtype=bool)  # partners followed without backtracking from now on
        frame = furthest_frame = 0
        last = clip.num_frames - 1
        while frame < last:
            starts.append((elites, elite_plans))
            steps = min(cfg.window_steps, last - frame)
            horizon = min(cfg.window_steps * cfg.horizon_windows, last - frame)
            target_frames = np.arange(frame + 1, frame + 1 + horizon)
            parents = np.arange(cfg.samples) % len(elites)
            plans = self._sample_plans(rng, elite_plans[parents], unperturbed=np.arange(cfg.samples) < len(elites))
            offsets = self._plan_offsets(plans, horizon)  # (B, horizon, H, D)
            targets = base_targets[target_frames][None] + offsets
            states = self.engine.rollout(elites.take(parents), targets)
            rollouts += cfg.samples * horizon
            partner_cost = self.partner_step_cost(states, offsets, clip, target_frames).sum(-2)  # (B, H)
            keep = np.argsort(self.ranking_score(partner_cost), kind="stable")[: cfg.elites]
            parent_keep, plan_keep = parents[keep], plans[keep]
            window_targets = base_targets[target_frames[:steps]][None] + self._plan_offsets(plan_keep, steps)
            # The kept plans' first window is committed, stepped once more for the warm starts.
            elites, _, _ = self.engine.advance(elites.take(parent_keep), window_targets)
            elite_plans = plan_keep
            history.append((parent_keep, window_targets))
            frame += steps
            window = len(history) - 1
            if cfg.backtrack_windows > 0:
                if window > last_failure_window + cfg.backtrack_windows:
                    retries = 0  # past the last trouble spot: a new failure gets its own retries
                failed = (self.body_distance(elites.physics, clip, frame).min(0) > cfg.failure_distance_m) & ~given_up  # (H,)
                if failed.any() and retries < cfg.max_backtracks:
                    retries, backtracks, last_failure_window = retries + 1, backtracks + 1, window
                    back_to = max(0, window + 1 - cfg.backtrack_windows)
                    elites, elite_plans = starts[back_to]
                    del history[back_to:], starts[back_to:]
                    frame = back_to * cfg.window_steps
                    continue
                given_up |= failed
            if progress is not None and frame > furthest_frame:
                progress(frame - furthest_frame)
            furthest_frame = max(furthest_frame, frame)
        # Trace the best final elite back to the first frame.
        chosen = 0  # elites are sorted by their last window's score
        windows = []
        for parent_of, window_targets in reversed(history):
            windows.append(window_targets[chosen])
            chosen = parent_of[chosen]
        pd_targets = np.concatenate(windows[::-1], axis=0)  # (T - 1, H, D)
        # The demonstration is the replay from the first state (exact: warm starts are carried).
        _, physics, torques, forces = self.engine.advance(first, pd_targets[None], contact_forces=True)
        physics = np.concatenate([first.physics, physics[0]], axis=0)
        frames = np.arange(1, clip.num_frames)
        cost = self.step_cost(physics[1:], pd_targets - base_targets[1:], clip, frames)
        return SamplingResult(
            pd_targets=pd_targets,
            physics=physics,
            joint_torque=torques[0],
            contact_forces=ContactForces(forces.partner_force_w[0], forces.ground_force_w[0]),
            cost=cost,
            rollout_clip=self.rollout_clip(physics, clip),
            rollouts=rollouts,
            wall_s=time.perf_counter() - start_time,
            backtracks=backtracks,
        )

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
