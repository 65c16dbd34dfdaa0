"""Batched online reaction synthesis: W pairs in Newton, the reactor policy acting in every world.

Per control step and world: the actor's next kinematic state comes from outside (its clip or a
live source), the actor is driven toward it by PD targets equal to its joint angles (or by given
targets, e.g. demo actions), and the reactor by the policy reading s_sim_t = (actor now, reactor
now, actor next). The features are reaction.learning.states' (the same as in training). Nothing
leaves the device in the step path: a world that turns non-finite is reset to its last reset
state by a mask, and counted. On CUDA the work around the physics step can be recorded once as
two CUDA graphs and replayed (``cuda_graph``): a step is then three graph launches (before the
physics, the physics, after it) instead of a few hundred small ones.

Shapes: W worlds, H = 2 humans per world, 24 bodies, 69 hinges.
"""

from __future__ import annotations

import torch

from reaction.humanoid import skeleton as sk
from reaction.learning.models import ReactorPolicy
from reaction.learning.states import policy_input
from reaction.sim.paired import PairedSimulation

STATE_KEYS = ("root_pos_w", "root_quat_w", "joint_angles", "root_lin_vel_w", "root_ang_vel_w", "joint_velocities")


class ReactionEnv:
    """The reactor policy in every world of a PairedSimulation; the actor is humanoid ``actor_index``."""

    def __init__(self, sim: PairedSimulation, policy: ReactorPolicy, actor_index: int = 0, cuda_graph: bool = False):
        """cuda_graph: on a CUDA simulation, run each step after the first as the replay of graphs
        recorded once (per variant: with or without given actor targets); ignored on the CPU."""
        if actor_index not in (0, 1):
            raise ValueError(f"actor index must be 0 or 1, got {actor_index}")
        self.sim = sim
        self.policy = policy.to(sim.torch_device).eval()
        self.actor, self.reactor = actor_index, 1 - actor_index
        W = sim.num_worlds
        self._start = {key: torch.zeros(W, 2, 4 if key == "root_quat_w" else sk.NUM_DOFS if key in ("joint_angles", "joint_velocities") else 3,
                                        device=sim.torch_device) for key in STATE_KEYS}  # fmt: skip
        self._start["root_quat_w"][..., 3] = 1.0
        self.nonfinite_resets = torch.zeros((), dtype=torch.long, device=sim.torch_device)
        self._targets = torch.zeros(W, 2, sk.NUM_DOFS, device=sim.torch_device)
        self._lower = torch.tensor(sk.DOF_LOWER_RAD, dtype=torch.float32, device=sim.torch_device)
        self._upper = torch.tensor(sk.DOF_UPPER_RAD, dtype=torch.float32, device=sim.torch_device)
        # A device constant: a tensor made from a Python list in the step would be a host-to-device
        # copy, which Torch follows with a stream synchronisation.
        self._identity_quat = torch.tensor([0.0, 0.0, 0.0, 1.0], device=sim.torch_device)
        self.use_cuda_graph = cuda_graph and sim.torch_device.type == "cuda"
        # Per variant (actor targets given or not): the input buffers the recorded graphs read,
        # and the graphs with the reactor targets' buffer once recorded.
        self._graph_inputs: dict[bool, tuple[dict[str, torch.Tensor], torch.Tensor | None]] = {}
        self._graphs: dict[bool, tuple[torch.cuda.CUDAGraph, torch.cuda.CUDAGraph, torch.Tensor]] = {}

    def reset(self, world_mask: torch.Tensor, actor: dict[str, torch.Tensor], reactor: dict[str, torch.Tensor]) -> None:
        """Reset the worlds where world_mask (W,) holds to the given states (W, ...) per human
        (keys STATE_KEYS; the others' rows are ignored); they are also the worlds' fallback."""
        state = {}
        for key in STATE_KEYS:
            pair = [None, None]
            pair[self.actor], pair[self.reactor] = actor[key], reactor[key]
            state[key] = torch.stack(pair, dim=1).to(self.sim.torch_device, torch.float32)
            # In place: a recorded step graph reads these buffers.
            self._start[key].copy_(torch.where(world_mask.reshape(-1, 1, 1), state[key], self._start[key]))
        self.sim.reset_masked(world_mask, **self._start)

    def observation(self, actor_next: dict[str, torch.Tensor]) -> torch.Tensor:
        """s_sim (W, 432) for the actor's next states (W, ...)."""
        sim, a, r = self.sim, self.actor, self.reactor
        body_pos, body_vel = sim.body_pos_w, sim.body_lin_vel_w  # (W, 2, 24, 3)
        # The simulation's own kinematics (a few kernels); the features equal body_states' (tested).
        next_pos, next_vel = sim.kinematic_body_states(a, actor_next["root_pos_w"], actor_next["root_quat_w"], actor_next["joint_angles"],
                                                       actor_next["root_lin_vel_w"], actor_next["root_ang_vel_w"], actor_next["joint_velocities"])  # fmt: skip
        return policy_input(body_pos[:, a], body_vel[:, a], body_pos[:, r], body_vel[:, r], next_pos, next_vel,
                            sim.root_pos_w[:, r], sim.root_quat_w[:, r])  # fmt: skip

    @torch.no_grad()
    def step(self, actor_next: dict[str, torch.Tensor], actor_pd_targets: torch.Tensor | None = None) -> torch.Tensor:
        """One control step of every world; returns the reactor's PD targets (W, 69) rad.

        actor_next: the actor's next state per world (keys STATE_KEYS, (W, ...)); actor_pd_targets:
        (W, 69) rad, default the next joint angles. A world whose actor input or physics is not
        finite restarts from its last reset state."""
        actor_next = {key: actor_next[key].to(self.sim.torch_device, torch.float32) for key in STATE_KEYS}
        if actor_pd_targets is not None:
            actor_pd_targets = actor_pd_targets.to(self.sim.torch_device, torch.float32)
        if not self.use_cuda_graph:
            return self._step(actor_next, actor_pd_targets)
        variant = actor_pd_targets is not None
        if variant not in self._graph_inputs:
            # The first step of a variant runs as is: it compiles and allocates what the
            # recording must find ready, and leaves the buffers the graph will read.
            self._graph_inputs[variant] = ({key: value.clone() for key, value in actor_next.items()},
                                           None if actor_pd_targets is None else actor_pd_targets.clone())  # fmt: skip
            return self._step(actor_next, actor_pd_targets)
        inputs, targets = self._graph_inputs[variant]
        for key, value in actor_next.items():
            inputs[key].copy_(value)
        if targets is not None:
            targets.copy_(actor_pd_targets)
        if variant not in self._graphs:
            # Two graphs around the physics step (itself a Warp graph): what leads to the PD
            # targets, and the recovery of broken worlds after it.
            act, recover = torch.cuda.CUDAGraph(), torch.cuda.CUDAGraph()
            with self.sim.record_graph(act):
                reactor_targets, finite_input = self._act(inputs, targets)
            with self.sim.record_graph(recover):
                self._recover(finite_input)
            self._graphs[variant] = (act, recover, reactor_targets)
        act, recover, reactor_targets = self._graphs[variant]
        act.replay()
        self.sim.step(self._targets)
        recover.replay()
        return reactor_targets.clone()

    def _step(self, actor_next: dict[str, torch.Tensor], actor_pd_targets: torch.Tensor | None) -> torch.Tensor:
        reactor_targets, finite_input = self._act(actor_next, actor_pd_targets)
        self.sim.step(self._targets)
        self._recover(finite_input)
        return reactor_targets

    def _act(self, actor_next: dict[str, torch.Tensor], actor_pd_targets: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Both humans' PD targets into self._targets; returns the reactor's (W, 69) and which
        worlds' actor input is finite (W,)."""
        finite_input = torch.stack([torch.isfinite(v).flatten(1).all(-1) for v in actor_next.values()]).all(0)
        clean = {key: torch.nan_to_num(value) for key, value in actor_next.items()}
        clean["root_quat_w"] = torch.where(finite_input[:, None], clean["root_quat_w"], self._identity_quat)
        # Targets past a hinge's range only push it into its limit: they are held at the range.
        reactor_targets = torch.maximum(torch.minimum(self.policy(self.observation(clean)), self._upper), self._lower)
        self._targets[:, self.actor] = clean["joint_angles"] if actor_pd_targets is None else actor_pd_targets
        self._targets[:, self.reactor] = reactor_targets
        self._targets.copy_(
            torch.where(finite_input[:, None, None] & torch.isfinite(self._targets), self._targets, self.sim.pd_target)
        )
        return reactor_targets, finite_input

    def _recover(self, finite_input: torch.Tensor) -> None:
        """Worlds whose input or physics is not finite restart from their last reset state."""
        broken = ~(torch.isfinite(self.sim.joint_q).flatten(1).all(-1) & finite_input)
        self.nonfinite_resets += broken.sum()
        self.sim.reset_masked(broken, **self._start)
