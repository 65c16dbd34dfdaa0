"""Batched paired-humanoid simulation on Newton's SolverMuJoCo.

W worlds, each holding H = 2 SMPL humanoids (actor = 0, reactor = 1) that collide with each other
and with the ground, never with another world. This module is the project's single Warp <-> Torch
boundary: every tensor it hands out is a zero-copy ``wp.to_torch`` view of Newton's own arrays
(or of arrays it owns), so writing to a view changes the simulation.

Layouts (leading shape (W, H)):
    body_pose_w      (W, H, 24, 7)  body origin position (m) and rotation (x, y, z, w), world frame
    body_twist_w     (W, H, 24, 6)  Newton body twist: COM linear velocity (m/s), angular velocity (rad/s)
    joint_q          (W, H, 76)     root position (3), root rotation (4), 69 hinge angles (rad)
    joint_qd         (W, H, 75)     root COM linear velocity (3, world), root angular velocity (3), 69 hinge rates
    pd_target        (W, H, 69)     PD position targets (rad)
    partner_force_w  (W, H, 24, 3)  contact force on each body from the partner (N), last substep
    ground_force_w   (W, H, 24, 3)  contact force on each body from the ground (N), last substep
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from dataclasses import dataclass, field

import torch
import warp as wp

from reaction.humanoid import skeleton as sk
from reaction.humanoid.mjcf import HumanoidConfig, humanoid_mjcf, rest_root_height
from reaction.math import quat_apply
from reaction.sim.contact_kernels import accumulate_contact_forces

HUMANOIDS_PER_WORLD = 2
ROOT_COORDS = 7  # position (3) + quaternion (4)
ROOT_DOFS = 6
COORDS_PER_HUMANOID = ROOT_COORDS + sk.NUM_DOFS
DOFS_PER_HUMANOID = ROOT_DOFS + sk.NUM_DOFS


@dataclass
class SimState:
    """Everything a world's next steps depend on, for n worlds (leading shape (n, ...)): joint
    coordinates and rates, PD targets, the constraint solver's warm start (its iterations start
    from the last step's accelerations), and the last step's contact forces."""

    joint_q: torch.Tensor  # (n, H, 76)
    joint_qd: torch.Tensor  # (n, H, 75)
    pd_target: torch.Tensor  # (n, H, 69)
    warmstart: torch.Tensor  # (n, H * 75)
    partner_force_w: torch.Tensor  # (n, H, 24, 3)
    ground_force_w: torch.Tensor  # (n, H, 24, 3)


def com_minus_origin_velocity(body_quat_w: torch.Tensor, ang_vel_w: torch.Tensor, com_b: torch.Tensor) -> torch.Tensor:
    """(..., 3) velocity of a body's COM minus that of its origin (m/s): omega x (R com_b). Newton's
    free joint moves with the pelvis COM, the project's root velocity is the pelvis origin's."""
    return torch.cross(ang_vel_w, quat_apply(body_quat_w, com_b), dim=-1)


def joint_coordinates(
    root_pos_w: torch.Tensor,
    root_quat_w: torch.Tensor,
    joint_angles: torch.Tensor,
    root_lin_vel_w: torch.Tensor,
    root_ang_vel_w: torch.Tensor,
    joint_velocities: torch.Tensor,
    root_com_b: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Newton's joint coordinates (..., 76) and rates (..., 75) of a humanoid from the project's
    (shapes as ``PairedSimulation.reset_worlds``; ``root_com_b`` (..., 3) the pelvis COM in its
    frame). The quaternion is normalised, and the free joint's linear rate is the pelvis COM's."""
    root_quat_w = root_quat_w / root_quat_w.norm(dim=-1, keepdim=True)
    root_com_vel_w = root_lin_vel_w + com_minus_origin_velocity(root_quat_w, root_ang_vel_w, root_com_b)
    return torch.cat([root_pos_w, root_quat_w, joint_angles], dim=-1), torch.cat([root_com_vel_w, root_ang_vel_w, joint_velocities], dim=-1)


class SimulationInputError(ValueError):
    """A caller handed the simulation a tensor or index it cannot accept."""


@dataclass(frozen=True)
class SolverConfig:
    """MuJoCo-Warp settings (see the humanoid spec's solver section)."""

    integrator: str = "implicitfast"
    cone: str = "pyramidal"
    impratio: float = 10.0
    iterations: int = 50
    ls_iterations: int = 20
    njmax_per_world: int = 450
    nconmax_per_world: int = 300


@dataclass(frozen=True)
class SimConfig:
    """A batch of paired-humanoid worlds.

    num_worlds: W, the number of independent worlds.
    device: Warp device name ("cpu", "cuda", "cuda:1"); tensors live there.
    physics_hz / control_hz: solver rate and PD-target rate; their ratio is the decimation.
    partner_offset_m: reactor root placement relative to the actor at rest, world frame.
    check_inputs: validate tensors handed to step/reset (NaN checks cost one host sync each).
    seed: for the callers' randomness (initial states, noise); the physics itself draws none, and
        on the CPU device a replay from the same reset and targets is bit-exact.
    cpu_solver: on the CPU, "warp" runs MuJoCo-Warp's kernels on the Warp CPU device (any number
        of worlds); "mujoco" runs MuJoCo's C library instead: one world only, about 10x faster,
        for single-pair demos and online synthesis.
    """

    num_worlds: int = 2
    device: str = "cpu"
    physics_hz: float = 120.0
    control_hz: float = 30.0
    actor: HumanoidConfig = field(default_factory=HumanoidConfig)
    reactor: HumanoidConfig = field(default_factory=HumanoidConfig)
    partner_offset_m: tuple[float, float, float] = (1.0, 0.0, 0.0)
    solver: SolverConfig = field(default_factory=SolverConfig)
    use_cuda_graph: bool = True
    check_inputs: bool = True
    seed: int = 0
    cpu_solver: str = "warp"

    @property
    def decimation(self) -> int:
        return int(round(self.physics_hz / self.control_hz))

    @property
    def physics_dt(self) -> float:
        return 1.0 / self.physics_hz

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz

    def validate(self) -> None:
        if self.num_worlds < 1:
            raise ValueError(f"num_worlds must be at least 1, got {self.num_worlds}")
        ratio = self.physics_hz / self.control_hz
        if self.control_hz <= 0 or abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(f"physics_hz ({self.physics_hz}) must be a positive multiple of control_hz ({self.control_hz})")
        if self.cpu_solver not in ("warp", "mujoco"):
            raise ValueError(f"cpu_solver must be 'warp' or 'mujoco', got {self.cpu_solver!r}")
        if self.cpu_solver == "mujoco" and (self.num_worlds != 1 or not self.device.startswith("cpu")):
            raise ValueError("cpu_solver='mujoco' simulates one world on the CPU: use num_worlds=1 and device='cpu'")


def resolve_device(name: str) -> wp.context.Device:
    """Warp device for a name, with an error that lists what this machine has."""
    try:
        return wp.get_device(name)
    except Exception as error:  # Warp raises RuntimeError/ValueError depending on the name
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"unknown or unavailable device {name!r}; this machine has: {available}") from error


def build_pair_builder(config: SimConfig):
    """Newton ModelBuilder holding one actor + reactor pair (one world's content)."""
    import newton

    actor_root = (0.0, 0.0, rest_root_height(config.actor))
    offset = config.partner_offset_m
    reactor_root = (offset[0], offset[1], rest_root_height(config.reactor) + offset[2])
    xml = humanoid_mjcf((config.actor, config.reactor), ("actor/", "reactor/"), (actor_root, reactor_root))
    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    builder.add_mjcf(xml, enable_self_collisions=True, parse_mujoco_options=False)
    if builder.body_count != HUMANOIDS_PER_WORLD * sk.NUM_BODIES or builder.joint_dof_count != HUMANOIDS_PER_WORLD * DOFS_PER_HUMANOID:
        raise RuntimeError(f"unexpected humanoid layout: {builder.body_count} bodies, {builder.joint_dof_count} DoFs")
    for humanoid in range(HUMANOIDS_PER_WORLD):
        first = humanoid * DOFS_PER_HUMANOID + ROOT_DOFS
        for dof in range(sk.NUM_DOFS):
            builder.joint_target_ke[first + dof] = float(sk.DOF_STIFFNESS[dof])
            builder.joint_target_kd[first + dof] = float(sk.DOF_DAMPING[dof])
            builder.joint_target_mode[first + dof] = int(newton.JointTargetMode.POSITION)
            builder.joint_effort_limit[first + dof] = sk.EFFORT_LIMIT_NM
    return builder


class PhysicsTimer:
    """Seconds spent in the physics of timed ``PairedSimulation.step`` calls (``time_physics``).

    On a GPU each step records a pair of timing events on the simulation's stream; ``seconds``
    waits for the device and adds them up (call it once a batch of steps is done, not per step).
    On the CPU a step's launches run before it returns, so the host clock times them."""

    def __init__(self, stream: wp.Stream | None):
        self._stream = stream
        self._events: list[tuple[wp.Event, wp.Event | None]] = []  # (start, stop) per timed step
        self._host_s = 0.0
        self._host_start = 0.0
        self.steps = 0
        self.folded_steps = 0  # of ``steps``, those whose time is in the total (all on the CPU)

    def start(self) -> None:
        self.steps += 1
        if self._stream is None:
            self._host_start = time.perf_counter()
            return
        self._events.append((self._stream.record_event(wp.Event(self._stream.device, enable_timing=True)), None))

    def stop(self) -> None:
        if self._stream is None:
            self._host_s += time.perf_counter() - self._host_start
            self.folded_steps += 1
            return
        begin, _ = self._events[-1]
        self._events[-1] = (begin, self._stream.record_event(wp.Event(self._stream.device, enable_timing=True)))

    def seconds(self) -> float:
        """Physics time of the timed steps so far (s); on a GPU this waits for the device."""
        return self._fold(len(self._events))

    def finished_seconds(self) -> float:
        """Physics time of the timed steps the device has finished so far (s), without waiting:
        what a long job can report while its latest steps are still queued."""
        finished = 0
        while finished < len(self._events) and self._events[finished][1] is not None and self._events[finished][1].is_complete:
            finished += 1
        return self._fold(finished)

    def _fold(self, count: int) -> float:
        """Adds the first ``count`` steps' events into the host total (waiting for them) and drops
        them, so that a long job keeps no more than one batch of events; returns the total."""
        if count:
            self._host_s += sum(wp.get_event_elapsed_time(begin, end) for begin, end in self._events[:count]) / 1e3
            self.folded_steps += count
            del self._events[:count]
        return self._host_s


class PairedSimulation:
    """N worlds x (actor, reactor), stepped at control rate with PD targets from one tensor."""

    def __init__(self, config: SimConfig):
        import newton

        config.validate()
        self.config = config
        self.device = resolve_device(config.device)
        self.torch_device = torch.device("cuda", self.device.ordinal) if self.device.is_cuda else torch.device("cpu")
        self.num_worlds = config.num_worlds
        self._newton = newton

        pair = build_pair_builder(config)
        builder = newton.ModelBuilder()
        builder.replicate(pair, config.num_worlds)
        builder.add_ground_plane(cfg=newton.ModelBuilder.ShapeConfig(mu=config.actor.friction))
        with wp.ScopedDevice(self.device):
            self.model = builder.finalize(device=self.device)
            solver_cfg = config.solver
            self.solver = newton.solvers.SolverMuJoCo(
                self.model,
                integrator=solver_cfg.integrator,
                cone=solver_cfg.cone,
                impratio=solver_cfg.impratio,
                iterations=solver_cfg.iterations,
                ls_iterations=solver_cfg.ls_iterations,
                njmax=solver_cfg.njmax_per_world,
                nconmax=solver_cfg.nconmax_per_world,
                use_mujoco_cpu=config.cpu_solver == "mujoco",
            )
            self._uses_mujoco_c = config.cpu_solver == "mujoco"
            if not self._uses_mujoco_c:
                self._quiet_iteration_warnings()
            self.state_0 = self.model.state()
            self.state_1 = self.model.state()
            self.control = self.model.control()
            newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.state_0)
            pipeline = newton.CollisionPipeline(self.model, rigid_contact_max=self.solver.get_max_contact_count())
            self.contacts = pipeline.contacts()
            kinds = {self.solver.ObservableKind.CONTACT_F}
            self.observables = self.solver.observables(kinds, contacts=self.contacts)
            rows = self.num_worlds * HUMANOIDS_PER_WORLD * sk.NUM_BODIES
            self._partner_force = wp.zeros(rows, dtype=wp.vec3)
            self._ground_force = wp.zeros(rows, dtype=wp.vec3)
            self._partner_contacts = wp.zeros(self.num_worlds, dtype=wp.int32)
            self._cross_world_contacts = wp.zeros(1, dtype=wp.int32)
            self._world_mask = wp.zeros(self.num_worlds + 1, dtype=wp.bool)
            self._humanoid_mask = wp.zeros(self.num_worlds * HUMANOIDS_PER_WORLD, dtype=wp.bool)
            # For kinematic_body_states: a scratch state and, per humanoid, a mask of its articulations.
            self._kinematic_state = self.model.state()
            self._kinematic_masks = [
                wp.array([h == humanoid for _ in range(self.num_worlds) for h in range(HUMANOIDS_PER_WORLD)], dtype=wp.bool)
                for humanoid in range(HUMANOIDS_PER_WORLD)
            ]

        self._bind_views()
        self._default_joint_q = self.joint_q.clone()
        # Body COM offsets in the body frame, (W, H, 24, 3): converts origin and COM velocities.
        self.body_com_b = wp.to_torch(self.model.body_com).view(self.num_worlds, HUMANOIDS_PER_WORLD, sk.NUM_BODIES, 3)
        self.pd_target.copy_(self.joint_angles)
        self.graph = None
        self._warp_stream = wp.get_stream(self.device) if self.device.is_cuda else None
        self._capture_stream = None  # the Warp view of Torch's stream while record_graph records
        self._physics_timer: PhysicsTimer | None = None  # set inside time_physics
        if self.device.is_cuda and config.use_cuda_graph:
            self._capture()
            self.reset_worlds(torch.arange(self.num_worlds, device=self.torch_device), **self.default_reset_state())

    def _capture(self) -> None:
        """Record one control step (all substeps) as a CUDA graph; the warm-up step before it
        compiles the kernels and allocates outside the capture."""
        with self._warp_scope(), wp.ScopedDevice(self.device):
            self._substeps()
            with wp.ScopedCapture() as capture:
                self._substeps()
        self.graph = capture.graph

    def set_solver_iterations(self, iterations: int) -> None:
        """Change the solver's iteration cap (the graph bakes it in: re-captured on the GPU).

        The solver stops early once a world has converged (MuJoCo's tolerance), but on the GPU
        every world waits for the slowest one, so the cap bounds the cost of a step. The warm-up
        step of a re-capture advances the simulation by one control step."""
        if iterations < 1:
            raise ValueError(f"solver iterations must be at least 1, got {iterations}")
        if self._uses_mujoco_c:
            self.solver.mj_model.opt.iterations = iterations
            return
        self.solver.mjw_model.opt.iterations = iterations
        if self.graph is not None:
            self._capture()

    def _quiet_iteration_warnings(self) -> None:
        """Hitting the (deliberately small) solver iteration caps is expected, not an overflow:
        keep MuJoCo-Warp's per-step warnings for real capacity overflows only."""
        import mujoco_warp

        options = self.solver.mjw_model.opt
        capped = int(mujoco_warp.OverflowType.ITERATIONS) | int(mujoco_warp.OverflowType.LS_ITERATIONS)
        options.warn_overflow = int(options.warn_overflow) & ~capped

    # ----------------------------------------------------------------------------------------
    # Views
    def _bind_views(self) -> None:
        W, H, B = self.num_worlds, HUMANOIDS_PER_WORLD, sk.NUM_BODIES
        self.body_pose_w = wp.to_torch(self.state_0.body_q).view(W, H, B, 7)
        self.body_twist_w = wp.to_torch(self.state_0.body_qd).view(W, H, B, 6)
        self.joint_q = wp.to_torch(self.state_0.joint_q).view(W, H, COORDS_PER_HUMANOID)
        self.joint_qd = wp.to_torch(self.state_0.joint_qd).view(W, H, DOFS_PER_HUMANOID)
        self.control_target = wp.to_torch(self.control.joint_target_q).view(W, H, -1)
        self.pd_target = self.control_target[..., -sk.NUM_DOFS :]
        if self._uses_mujoco_c:
            # MuJoCo's C data lives in numpy: this one tensor is refreshed after every step.
            self.joint_torque = torch.zeros(W, H, sk.NUM_DOFS)
        else:
            self.joint_torque = wp.to_torch(self.solver.mjw_data.actuator_force).view(W, H, -1)
        self.partner_force_w = wp.to_torch(self._partner_force).view(W, H, B, 3)
        self.ground_force_w = wp.to_torch(self._ground_force).view(W, H, B, 3)
        self.partner_contacts_per_world = wp.to_torch(self._partner_contacts)
        self.cross_world_contacts = wp.to_torch(self._cross_world_contacts)

    @property
    def body_pos_w(self) -> torch.Tensor:
        """(W, H, 24, 3) body origin positions (m), a view."""
        return self.body_pose_w[..., :3]

    @property
    def body_quat_w(self) -> torch.Tensor:
        """(W, H, 24, 4) body rotations (x, y, z, w), a view."""
        return self.body_pose_w[..., 3:7]

    @property
    def body_ang_vel_w(self) -> torch.Tensor:
        """(W, H, 24, 3) body angular velocities (rad/s), a view."""
        return self.body_twist_w[..., 3:6]

    @property
    def body_lin_vel_w(self) -> torch.Tensor:
        """(W, H, 24, 3) linear velocity of each body's origin (m/s); computed from the COM twist."""
        return self.body_twist_w[..., :3] - com_minus_origin_velocity(self.body_quat_w, self.body_ang_vel_w, self.body_com_b)

    @property
    def root_pos_w(self) -> torch.Tensor:
        return self.joint_q[..., 0:3]

    @property
    def root_quat_w(self) -> torch.Tensor:
        return self.joint_q[..., 3:7]

    @property
    def joint_angles(self) -> torch.Tensor:
        """(W, H, 69) hinge angles (rad), a view."""
        return self.joint_q[..., ROOT_COORDS:]

    @property
    def joint_velocities(self) -> torch.Tensor:
        """(W, H, 69) hinge rates (rad/s), a view."""
        return self.joint_qd[..., ROOT_DOFS:]

    # ----------------------------------------------------------------------------------------
    # Stepping
    def _substeps(self) -> None:
        dt = self.config.physics_dt
        for substep in range(self.config.decimation):
            last = substep == self.config.decimation - 1
            self.solver.step(self.state_0, self.state_1, self.control, self.contacts, dt, observables=self.observables if last else None)
            self.state_0, self.state_1 = self.state_1, self.state_0
        if self.config.decimation % 2 == 1:
            # Keep the views bound to state_0's arrays: copy the result back after an odd count.
            self.state_0, self.state_1 = self.state_1, self.state_0
            self.state_0.assign(self.state_1)
        self._sort_contacts()

    def _sort_contacts(self) -> None:
        self._partner_force.zero_()
        self._ground_force.zero_()
        self._partner_contacts.zero_()
        wp.launch(
            accumulate_contact_forces,
            dim=self.contacts.rigid_contact_max,
            inputs=[
                self.contacts.rigid_contact_count,
                self.contacts.rigid_contact_shape0,
                self.contacts.rigid_contact_shape1,
                self.observables.contact_f,
                self.model.shape_body,
                sk.NUM_BODIES,
                HUMANOIDS_PER_WORLD,
            ],
            outputs=[self._partner_force, self._ground_force, self._partner_contacts, self._cross_world_contacts],
            device=self.device,
        )

    def step(self, pd_target: torch.Tensor | None = None) -> None:
        """Advance one control step (decimation physics substeps) with PD targets (W, H, 69) in rad."""
        if self._capture_stream is not None:
            raise SimulationInputError(
                "the physics step cannot be recorded into a Torch graph (record_graph): MuJoCo-Warp's solver loop is a "
                "conditional graph node that restarts the capture, which Torch's allocator does not follow; record the "
                "work before and after the step as graphs of their own"
            )
        if pd_target is not None:
            self._check_tensor("pd_target", pd_target, (self.num_worlds, HUMANOIDS_PER_WORLD, sk.NUM_DOFS))
            self.pd_target.copy_(pd_target)
        with self._warp_scope(), wp.ScopedDevice(self.device):
            if self._physics_timer is not None:
                self._physics_timer.start()
            if self.graph is not None:
                wp.capture_launch(self.graph)
            else:
                self._substeps()
            if self._physics_timer is not None:
                self._physics_timer.stop()
        if self._uses_mujoco_c:
            self.joint_torque.view(-1).copy_(torch.from_numpy(self.solver.mj_data.actuator_force))

    @contextlib.contextmanager
    def time_physics(self):
        """Time the physics of every ``step`` inside (its substeps, not the work around them) and
        yield the ``PhysicsTimer``: how much of an environment's step the solver takes. On a GPU
        the times come from events on the simulation's stream, so timing adds no host waits."""
        if self._physics_timer is not None:
            raise SimulationInputError("time_physics is already active on this simulation")
        self._physics_timer = PhysicsTimer(self._warp_stream)
        try:
            yield self._physics_timer
        finally:
            self._physics_timer = None

    @contextlib.contextmanager
    def record_graph(self, graph: torch.cuda.CUDAGraph):
        """Record the Torch and the simulation's Warp work issued inside into ``graph`` (CUDA).

        Both run on one Torch stream that Warp knows as an external capture, so an environment's
        work around the physics step (features, the simulation's kinematics, policy, PD targets,
        masked resets) becomes one graph launch instead of a few hundred small ones. The physics
        step itself is not allowed inside (it is a graph of its own, see ``step``). The work inside
        is recorded, not run, and must not wait for the host (no ``.item()``, no input checks); the
        tensors it reads and writes must keep their storage between replays (update them in place)."""
        if not self.device.is_cuda:
            raise SimulationInputError("CUDA graphs need a CUDA device")
        stream = torch.cuda.Stream(self.torch_device)
        stream.wait_stream(torch.cuda.current_stream(self.torch_device))
        warp_stream = wp.stream_from_torch(stream)
        # One capture mode on both sides (Warp's default): Warp resumes an external capture in it.
        with (
            wp.ScopedDevice(self.device),
            wp.ScopedStream(warp_stream, sync_enter=False),
            torch.cuda.graph(graph, stream=stream, capture_error_mode="thread_local"),
        ):
            wp.capture_begin(stream=warp_stream, external=True, force_module_load=False, capture_mode=wp.CaptureMode.THREAD_LOCAL)
            self._capture_stream = warp_stream
            try:
                yield
            finally:
                self._capture_stream = None
                wp.capture_end(stream=warp_stream)

    @contextlib.contextmanager
    def _warp_scope(self):
        """Order Warp's stream after Torch's queued work and Torch's after Warp's (no host sync)."""
        if self._capture_stream is not None:
            # Recording: Warp and Torch already share the capturing stream.
            with wp.ScopedStream(self._capture_stream, sync_enter=False):
                yield
            return
        if self._warp_stream is None:
            yield
            return
        torch_stream = torch.cuda.current_stream(self.torch_device)
        self._warp_stream.wait_stream(wp.stream_from_torch(torch_stream))
        try:
            yield
        finally:
            torch_stream.wait_stream(wp.stream_to_torch(self._warp_stream))

    # ----------------------------------------------------------------------------------------
    # Reset
    def default_reset_state(self, num: int | None = None) -> dict[str, torch.Tensor]:
        """Rest pose of both humanoids at their build placement, for ``num`` worlds (default all)."""
        num = self.num_worlds if num is None else num
        q = self._default_joint_q[:1].expand(num, -1, -1)
        return {
            "root_pos_w": q[..., 0:3].clone(),
            "root_quat_w": q[..., 3:7].clone(),
            "joint_angles": q[..., ROOT_COORDS:].clone(),
        }

    def reset_worlds(
        self,
        world_ids: torch.Tensor,
        root_pos_w: torch.Tensor,
        root_quat_w: torch.Tensor,
        joint_angles: torch.Tensor,
        root_lin_vel_w: torch.Tensor | None = None,
        root_ang_vel_w: torch.Tensor | None = None,
        joint_velocities: torch.Tensor | None = None,
    ) -> None:
        """Put the chosen worlds exactly into the given state; other worlds are untouched.

        world_ids: (n,) long indices (or a (W,) bool mask). Per-world tensors have leading (n, 2):
        root_pos_w (n, 2, 3) m, root_quat_w (n, 2, 4) xyzw, joint_angles (n, 2, 69) rad,
        root_lin_vel_w (n, 2, 3) m/s of the pelvis origin, root_ang_vel_w (n, 2, 3) rad/s,
        joint_velocities (n, 2, 69) rad/s (velocities default to zero). PD targets of the reset
        worlds are set to the given joint angles.
        """
        world_ids = self._check_world_ids(world_ids)
        n, H = world_ids.shape[0], HUMANOIDS_PER_WORLD
        given = {"root_pos_w": root_pos_w, "root_quat_w": root_quat_w, "joint_angles": joint_angles,
                 "root_lin_vel_w": root_lin_vel_w, "root_ang_vel_w": root_ang_vel_w, "joint_velocities": joint_velocities}  # fmt: skip
        full = {}
        for name, value in given.items():
            width = {"root_quat_w": 4, "joint_angles": sk.NUM_DOFS, "joint_velocities": sk.NUM_DOFS}.get(name, 3)
            if value is None:
                value = torch.zeros(n, H, width, device=self.torch_device)
            self._check_tensor(name, value, (n, H, width))
            full[name] = torch.zeros(self.num_worlds, H, width, device=self.torch_device)
            full[name][world_ids] = value
        mask = torch.zeros(self.num_worlds, dtype=torch.bool, device=self.torch_device)
        mask[world_ids] = True
        # A unit quaternion where no world is reset (masked out below); adding it to the reset
        # worlds' rotations instead would halve their angles after normalisation.
        full["root_quat_w"][~mask, :, 3] = 1.0
        self.reset_masked(mask, **full)

    def reset_masked(
        self,
        world_mask: torch.Tensor,
        root_pos_w: torch.Tensor,
        root_quat_w: torch.Tensor,
        joint_angles: torch.Tensor,
        root_lin_vel_w: torch.Tensor,
        root_ang_vel_w: torch.Tensor,
        joint_velocities: torch.Tensor,
    ) -> None:
        """Reset the worlds where ``world_mask`` (W,) is true from full-batch (W, 2, ...) tensors.

        Entirely on the device (no host sync): the training loop's path. Shapes as reset_worlds.
        """
        mask = world_mask.reshape(self.num_worlds, 1, 1)
        new_q, new_qd = joint_coordinates(root_pos_w, root_quat_w, joint_angles, root_lin_vel_w, root_ang_vel_w, joint_velocities,
                                          self.body_com_b[:, :, 0])  # fmt: skip
        self.joint_q.copy_(torch.where(mask, new_q, self.joint_q))
        self.joint_qd.copy_(torch.where(mask, new_qd, self.joint_qd))
        self.pd_target.copy_(torch.where(mask, joint_angles, self.pd_target))

        warp_world_mask = wp.to_torch(self._world_mask)
        warp_world_mask[: self.num_worlds] = world_mask
        # fill_, not an item assignment: assigning a Python scalar to one element copies a host
        # tensor to the device, a stream sync that a CUDA graph capture refuses.
        warp_world_mask[self.num_worlds :].fill_(False)
        wp.to_torch(self._humanoid_mask).view(self.num_worlds, HUMANOIDS_PER_WORLD).copy_(world_mask[:, None].expand(-1, HUMANOIDS_PER_WORLD))
        with self._warp_scope(), wp.ScopedDevice(self.device):
            # Clear MuJoCo's warm start and applied forces of these worlds so the reset is exact.
            self.solver.reset(self.state_0, world_mask=self._world_mask, flags=self._newton.StateFlags.NONE)
            self._newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._humanoid_mask)
        # masked_fill, not a multiply: a diverged world's NaN forces must be cleared too.
        reset_rows = world_mask.reshape(self.num_worlds, 1, 1, 1)
        self.partner_force_w.masked_fill_(reset_rows, 0.0)
        self.ground_force_w.masked_fill_(reset_rows, 0.0)
        self.partner_contacts_per_world.masked_fill_(world_mask, 0)

    # ----------------------------------------------------------------------------------------
    # Saving, restoring and copying world states (on the device, batched)
    def _warmstart(self) -> torch.Tensor:
        """(W, H * 75) view of the solver's acceleration warm start."""
        if self._uses_mujoco_c:
            return torch.from_numpy(self.solver.mj_data.qacc_warmstart).view(1, -1)
        return wp.to_torch(self.solver.mjw_data.qacc_warmstart).view(self.num_worlds, -1)

    def save_state(self, world_ids: torch.Tensor | None = None) -> SimState:
        """A copy of the state of the worlds ``world_ids`` (default all)."""
        ids = torch.arange(self.num_worlds, device=self.torch_device) if world_ids is None else self._check_world_ids(world_ids)
        warmstart = self._warmstart()
        return SimState(
            joint_q=self.joint_q[ids].clone(),
            joint_qd=self.joint_qd[ids].clone(),
            pd_target=self.pd_target[ids].clone(),
            warmstart=warmstart[ids.to(warmstart.device)].clone().to(self.torch_device),
            partner_force_w=self.partner_force_w[ids].clone(),
            ground_force_w=self.ground_force_w[ids].clone(),
        )

    def restore_state(self, state: SimState, world_ids: torch.Tensor | None = None) -> None:
        """Put saved states into the worlds ``world_ids`` (default all; one saved state per world,
        so taking the same saved state several times copies one world into several). From the
        restored state a world steps exactly as the saved world did (bit for bit on the CPU)."""
        ids = torch.arange(self.num_worlds, device=self.torch_device) if world_ids is None else self._check_world_ids(world_ids)
        if state.joint_q.shape[0] != ids.shape[0]:
            raise SimulationInputError(f"{state.joint_q.shape[0]} saved states for {ids.shape[0]} worlds")
        self.joint_q[ids] = state.joint_q
        self.joint_qd[ids] = state.joint_qd
        self.pd_target[ids] = state.pd_target
        warmstart = self._warmstart()
        warmstart[ids.to(warmstart.device)] = state.warmstart.to(warmstart.device)
        self.partner_force_w[ids] = state.partner_force_w
        self.ground_force_w[ids] = state.ground_force_w
        mask = torch.zeros(self.num_worlds, dtype=torch.bool, device=self.torch_device)
        mask[ids] = True
        wp.to_torch(self._humanoid_mask).view(self.num_worlds, HUMANOIDS_PER_WORLD).copy_(mask[:, None].expand(-1, HUMANOIDS_PER_WORLD))
        with self._warp_scope(), wp.ScopedDevice(self.device):
            self._newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._humanoid_mask)

    def copy_worlds(self, source_ids: torch.Tensor, target_ids: torch.Tensor) -> None:
        """World target_ids[i] := world source_ids[i] (a source may be copied into several targets)."""
        self.restore_state(self.save_state(source_ids), target_ids)

    # ----------------------------------------------------------------------------------------
    # Kinematics of given coordinates (a reference, a partner's next state), not of the simulation
    def kinematic_body_states(
        self,
        humanoid: int,
        root_pos_w: torch.Tensor,
        root_quat_w: torch.Tensor,
        joint_angles: torch.Tensor,
        root_lin_vel_w: torch.Tensor,
        root_ang_vel_w: torch.Tensor,
        joint_velocities: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Body origins (W, 24, 3) m and their linear velocities (W, 24, 3) m/s of humanoid
        ``humanoid`` (0 actor, 1 reactor) of every world if it were at the given coordinates
        (W, ...): root pose (3), (4) xyzw, world-frame root velocities (3), (3), 69 hinge angles and
        rates. Newton's forward kinematics on a scratch state, so the bodies, their frames and the
        velocity convention are the simulation's (``body_pos_w``, ``body_lin_vel_w``); the simulated
        state is untouched. A few kernel launches on the device, where the same quantity through
        Torch's forward kinematics and its derivative (``reaction.learning.states.body_states``)
        takes about a thousand small operations."""
        if humanoid not in range(HUMANOIDS_PER_WORLD):
            raise SimulationInputError(f"humanoid must be 0 (actor) or 1 (reactor), got {humanoid}")
        W, H, B = self.num_worlds, HUMANOIDS_PER_WORLD, sk.NUM_BODIES
        state = self._kinematic_state
        joint_q = wp.to_torch(state.joint_q).view(W, H, COORDS_PER_HUMANOID)[:, humanoid]
        joint_qd = wp.to_torch(state.joint_qd).view(W, H, DOFS_PER_HUMANOID)[:, humanoid]
        q, qd = joint_coordinates(root_pos_w, root_quat_w, joint_angles, root_lin_vel_w, root_ang_vel_w, joint_velocities,
                                  self.body_com_b[:, humanoid, 0])  # fmt: skip
        joint_q.copy_(q)
        joint_qd.copy_(qd)
        with self._warp_scope(), wp.ScopedDevice(self.device):
            self._newton.eval_fk(self.model, state.joint_q, state.joint_qd, state, mask=self._kinematic_masks[humanoid])
        body_pose = wp.to_torch(state.body_q).view(W, H, B, 7)[:, humanoid]
        body_twist = wp.to_torch(state.body_qd).view(W, H, B, 6)[:, humanoid]
        body_lin_vel_w = body_twist[..., :3] - com_minus_origin_velocity(body_pose[..., 3:7], body_twist[..., 3:6], self.body_com_b[:, humanoid])
        return body_pose[..., :3].clone(), body_lin_vel_w

    # ----------------------------------------------------------------------------------------
    # Input checks: shapes are free; NaN checks sync with the host, so they can be switched off.
    def _check_tensor(self, name: str, value: torch.Tensor, shape: tuple[int, ...]) -> None:
        if not isinstance(value, torch.Tensor):
            raise SimulationInputError(f"{name} must be a torch.Tensor of shape {shape}, got {type(value).__name__}")
        if tuple(value.shape) != shape:
            raise SimulationInputError(f"{name} must have shape {shape}, got {tuple(value.shape)}")
        if value.device != self.torch_device:
            raise SimulationInputError(f"{name} is on {value.device}, the simulation runs on {self.torch_device}")
        if self.config.check_inputs and not bool(torch.isfinite(value).all()):
            raise SimulationInputError(f"{name} contains NaN or infinite values")

    def _check_world_ids(self, world_ids: torch.Tensor) -> torch.Tensor:
        if not isinstance(world_ids, torch.Tensor):
            world_ids = torch.as_tensor(world_ids)
        if world_ids.dtype == torch.bool:
            if world_ids.shape != (self.num_worlds,):
                raise SimulationInputError(f"a world mask must have shape ({self.num_worlds},), got {tuple(world_ids.shape)}")
            world_ids = world_ids.nonzero().squeeze(-1)
        world_ids = world_ids.to(self.torch_device, torch.long).reshape(-1)
        if self.config.check_inputs and world_ids.numel() > 0:
            low, high = int(world_ids.min()), int(world_ids.max())
            if low < 0 or high >= self.num_worlds:
                raise SimulationInputError(f"world index out of range: got [{low}, {high}] for {self.num_worlds} worlds")
        return world_ids

    # ----------------------------------------------------------------------------------------
    def summary(self) -> dict:
        masses = wp.to_torch(self.model.body_mass).view(self.num_worlds, HUMANOIDS_PER_WORLD, sk.NUM_BODIES)
        return {
            "worlds": self.num_worlds,
            "device": str(self.device),
            "physics_hz": self.config.physics_hz,
            "control_hz": self.config.control_hz,
            "humanoid_mass_kg": [float(m) for m in masses[0].sum(-1).cpu()],
            "config": dataclasses.asdict(self.config),
        }
