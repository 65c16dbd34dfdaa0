"""Learning the reactor from demonstrations, in stages (paper: "Forward Dynamics Model Training",
"Forward Dynamics Guided 4D Imitation Learning", "Iterative Generalist-Specialist Learning").

    vae     state VAE (E_s, D_s) and action VAE (E_a, D_a) on single-human states and PD targets
    fdm     F(z_s_t, z_a_t) -> z_s_t+1, InfoNCE against the batch's next and current states
    policy  pi(a | s_sim) with L_bc + L_fd + L_reg; E_s, E_a and F frozen
    igsl    k-means of the training windows' state embeddings; per round: the generalist copied
            into one specialist per cluster, each fine-tuned on its cluster, then distilled back
            into the generalist; the best generalist by validation action error is the reactor

Every stage writes OUT/STAGE.pt (its models, config, data hash and validation metrics) and, while
it runs, OUT/STAGE.partial.pt (with the optimizer) every ``checkpoint_interval`` steps; a rerun
with resume skips finished stages of the same config and data and continues a partial one.
OUT/reactor.pt is the final policy, all synthesis needs.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import uuid
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from reaction.humanoid import skeleton as sk
from reaction.io.files import atomic_write_text
from reaction.io.weights import load_weights, save_weights
from reaction.learning.losses import info_nce, latent_l2, top1_accuracy
from reaction.learning.models import VAE, ForwardDynamics, ReactorPolicy
from reaction.learning.states import FEATURES_VERSION, SIM_INPUT_FEATURES, STATE_FEATURES, state_positions
from tasks.reaction.data import NUM_ACTIONS, ReactorData, ReactorDataConfig, ReactorSplit, load_reactor_data

CHECKPOINT_FORMAT = "physreaction-reactor-1"
STAGES = ("vae", "fdm", "policy", "igsl")
LossKind = Literal["contrastive", "l2"]


@dataclass(frozen=True)
class VaeConfig:
    steps: int = 3000
    batch_size: int = 1024
    learning_rate: float = 1e-3
    kl_weight: float = 1e-5
    """weight of the KL term against the mean squared normalised reconstruction. The FDM's
    positives and negatives are encoded states one control step (about 17 mm of body motion)
    apart, so the latent must keep millimetres: at 1e-3 the KL held the state VAE at 29 mm on
    the validation clips (23 mm at 1e-5)"""
    state_latent: int = 64
    action_latent: int = 64
    """the 69 PD targets need about as many: with 32 the action VAE missed them by 0.087 rad on
    the validation clips (0.025 with 64), and the FDM, which sees the action only through this
    latent, ranked the true next state first for 70% of them instead of 90% (KL 1e-5 both)"""
    hidden: tuple[int, ...] = (512, 512)


@dataclass(frozen=True)
class FdmConfig:
    steps: int = 3000
    batch_size: int = 1024
    """the paper's N: each prediction's negatives are the other 1023 next states and all 1024 current ones"""
    learning_rate: float = 1e-3
    hidden: tuple[int, ...] = (512, 512)
    loss: LossKind = "contrastive"
    """contrastive: InfoNCE (the paper); l2: squared latent distance (the ablation)"""
    temperature: float = 0.07


@dataclass(frozen=True)
class PolicyConfig:
    steps: int = 3000
    batch_size: int = 1024
    learning_rate: float = 5e-4
    hidden: tuple[int, ...] = (1024, 512)
    init_std: float = 0.3
    """the policy's initial std, in normalised action units"""
    bc_weight: float = 1.0
    fd_weight: float = 1.0
    """weight of L_fd; 0 is the no-FDM ablation"""
    reg_weight: float = 1e-3
    """weight of L_reg, the squared normalised action (rad would weigh hips over wrists)"""
    loss: LossKind = "contrastive"
    """contrastive: L_bc and L_fd as InfoNCE (the paper); l2: squared distances (the ablation)"""
    fdm_horizons: tuple[int, ...] = (1,)
    """steps F is chained over on the policy's own actions: (1,), (50,) or (1, 50)"""
    temperature: float = 0.07


@dataclass(frozen=True)
class IgslConfig:
    rounds: int = 3
    clusters: int = 10
    window_steps: int = 30
    """the clustered unit: windows of this many steps (1 s) of an item"""
    specialist_steps: int = 1000
    distill_steps: int = 2000
    learning_rate: float = 2e-4


@dataclass
class ReactorTrainingConfig:
    demos: Path
    """the demonstration dataset folder (`physreaction demos generate`)"""
    out: Path
    """stage checkpoints, reactor.pt, metrics.json, scalars.jsonl and TensorBoard events"""
    device: str = "cpu"
    seed: int = 0
    data: ReactorDataConfig = field(default_factory=ReactorDataConfig)
    vae: VaeConfig = field(default_factory=VaeConfig)
    fdm: FdmConfig = field(default_factory=FdmConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    igsl: IgslConfig = field(default_factory=IgslConfig)
    checkpoint_interval: int = 500
    """steps between a running stage's partial checkpoints"""
    log_interval: int = 50
    """steps between logged losses"""
    validation_batches: int = 4
    """batches of batch_size validation samples behind every validation number"""

    def check(self) -> None:
        self.data.check()
        for name in ("vae", "fdm", "policy"):
            stage = getattr(self, name)
            if stage.steps < 0 or stage.batch_size < 2 or not stage.learning_rate > 0:
                raise ValueError(f"{name}: steps must be >= 0, the batch at least 2 and the learning rate positive")
        if not self.policy.fdm_horizons or min(self.policy.fdm_horizons) < 1:
            raise ValueError(f"FDM horizons must be a non-empty list of step counts >= 1, got {self.policy.fdm_horizons}")
        if self.igsl.rounds < 0 or self.igsl.clusters < 1 or self.igsl.window_steps < 1:
            raise ValueError("IGSL needs rounds >= 0, at least one cluster and windows of at least one step")

    def stage_config(self, stage: str) -> dict:
        """What a stage's checkpoint must match: its own settings and those of the stages before it."""
        upstream = STAGES[: STAGES.index(stage) + 1]
        return json.loads(json.dumps({"seed": self.seed, "data": dataclasses.asdict(self.data),
                                      **{name: dataclasses.asdict(getattr(self, name)) for name in upstream}}))  # fmt: skip


class ReactorCheckpointError(ValueError):
    """A reactor checkpoint that is not of this format, stage, config or data."""


# ----------------------------------------------------------------------------------------------
# Checkpoints: plain dicts of tensors and JSON-like values, readable with weights_only=True.


def save_checkpoint(path: Path, payload: dict) -> None:
    humanoid = {"features": FEATURES_VERSION, "bodies": sk.NUM_BODIES, "dofs": sk.NUM_DOFS}
    save_weights(path, {"format": CHECKPOINT_FORMAT, "humanoid": humanoid, **payload})


def load_checkpoint(path: Path, device: str | torch.device = "cpu") -> dict:
    return load_weights(path, CHECKPOINT_FORMAT, "reactor checkpoint", device, ReactorCheckpointError)


def build_models(config: ReactorTrainingConfig) -> dict[str, nn.Module]:
    return {
        "state_vae": VAE(STATE_FEATURES, config.vae.state_latent, config.vae.hidden),
        "action_vae": VAE(NUM_ACTIONS, config.vae.action_latent, config.vae.hidden),
        "fdm": ForwardDynamics(config.vae.state_latent, config.vae.action_latent, config.fdm.hidden),
        "policy": ReactorPolicy(SIM_INPUT_FEATURES, NUM_ACTIONS, config.policy.hidden, config.policy.init_std),
    }


def load_reactor_policy(path: str | Path, device: str | torch.device = "cpu") -> tuple[ReactorPolicy, dict]:
    """The reactor policy of OUT/reactor.pt (or of any stage checkpoint holding one), in eval mode,
    and the checkpoint's metadata."""
    payload = load_checkpoint(Path(path), device)
    if "policy" not in payload.get("models", {}):
        raise ReactorCheckpointError(f"{path}: holds no reactor policy (stage {payload.get('stage')!r})")
    wanted = {"features": FEATURES_VERSION, "bodies": sk.NUM_BODIES, "dofs": sk.NUM_DOFS}
    if payload.get("humanoid") != wanted:
        raise ReactorCheckpointError(
            f"{path}: a reactor for another humanoid or features ({payload.get('humanoid')}; this build: {wanted})"
        )
    policy_config = PolicyConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in payload["config"]["policy"].items()})
    policy = ReactorPolicy(SIM_INPUT_FEATURES, NUM_ACTIONS, policy_config.hidden, policy_config.init_std).to(device)
    policy.load_state_dict(payload["models"]["policy"])
    return policy.eval(), {k: v for k, v in payload.items() if k != "models"}


# ----------------------------------------------------------------------------------------------
# Losses of the stages over batches of a split (pure functions of the models and tensors).


def single_human_batch(split: ReactorSplit, batch: int, generator: torch.Generator):
    """(s_t, a_t, s_t+1) of random persons and steps: (B, 144), (B, 69), (B, 144)."""
    steps, persons = split.sample(batch, 1, generator)
    return split.state[steps, persons], split.action[steps, persons], split.state[steps + 1, persons]


def fdm_loss(models, state, action, next_state, config: FdmConfig) -> torch.Tensor:
    with torch.no_grad():
        z_state, z_action, z_next = (
            models["state_vae"].embed(state),
            models["action_vae"].embed(action),
            models["state_vae"].embed(next_state),
        )
    prediction = models["fdm"](z_state, z_action)
    if config.loss == "l2":
        return latent_l2(prediction, z_next)
    # Paper's L_f: the positive is sample i's true next state; the negatives are the batch's other
    # next states and all current states (so that predicting "no change" is wrong).
    return info_nce(prediction, z_next, extra_negatives=z_state, temperature=config.temperature)


def policy_losses(models, split: ReactorSplit, steps: torch.Tensor, persons: torch.Tensor, config: PolicyConfig,
                  policy: ReactorPolicy | None = None, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:  # fmt: skip
    """L_bc, L_fd (summed over the horizons), L_reg and their weighted total for the batch of
    (step, reactor) starts; the encoders and F are used, never trained. The policy's action
    draws come from ``generator``."""
    policy = models["policy"] if policy is None else policy
    state_vae, action_vae, fdm = models["state_vae"], models["action_vae"], models["fdm"]
    action = policy.sample(split.sim_input[steps, persons], generator)
    z_action = action_vae.embed(action)
    with torch.no_grad():
        z_true = action_vae.embed(split.action[steps, persons])
    if config.loss == "l2":
        bc = (policy.action_normalizer(action) - policy.action_normalizer(split.action[steps, persons])).pow(2).sum(-1).mean()
    else:  # paper's L_bc: the policy's action must be recognised as its own demo action in the batch
        bc = info_nce(z_action, z_true, temperature=config.temperature)
    fd = torch.zeros((), device=action.device)
    if config.fd_weight > 0:
        with torch.no_grad():
            z_now = state_vae.embed(split.state[steps, persons])
        z_state = z_now
        horizons = sorted(config.fdm_horizons)
        for k in range(1, horizons[-1] + 1):
            # Forecasting: F is chained on the policy's actions at the demo's states (teacher-forced).
            z_step = z_action if k == 1 else action_vae.embed(policy.sample(split.sim_input[steps + k - 1, persons], generator))
            z_state = fdm(z_state, z_step)
            if k in horizons:
                with torch.no_grad():
                    z_target = state_vae.embed(split.state[steps + k, persons])
                if config.loss == "l2":
                    fd = fd + latent_l2(z_state, z_target)
                else:  # paper's L_fd: the forecast must pick the true reactor state among the batch's
                    fd = fd + info_nce(z_state, z_target, extra_negatives=z_now, temperature=config.temperature)
    reg = policy.normalized_mean(split.sim_input[steps, persons]).pow(2).mean()
    total = config.bc_weight * bc + config.fd_weight * fd + config.reg_weight * reg
    return {"total": total, "bc": bc, "fd": fd, "reg": reg}


# ----------------------------------------------------------------------------------------------
# Validation numbers (fixed draws, so that runs and rounds compare).


@torch.no_grad()
def validation_metrics(
    models, split: ReactorSplit, config: ReactorTrainingConfig, stage: str, policy: ReactorPolicy | None = None
) -> dict[str, float]:
    generator = torch.Generator(device=split.state.device).manual_seed(12345)
    batch = config.fdm.batch_size
    sums: dict[str, float] = {}

    def add(name, value):
        sums[name] = sums.get(name, 0.0) + float(value) / config.validation_batches

    for _ in range(config.validation_batches):
        state, action, next_state = single_human_batch(split, batch, generator)
        if stage == "vae":
            reconstruction = models["state_vae"].decode(models["state_vae"].embed(state))
            add(
                "state_position_error_mm", 1000.0 * (state_positions(reconstruction) - state_positions(state)).norm(dim=-1).mean()
            )
            add("action_error_rad", (models["action_vae"].decode(models["action_vae"].embed(action)) - action).abs().mean())
        elif stage == "fdm":
            z_state = models["state_vae"].embed(state)
            prediction = models["fdm"](z_state, models["action_vae"].embed(action))
            z_next = models["state_vae"].embed(next_state)
            # "the true next state among the batch's": candidates are the batch's next states only
            add("top1_next_state", top1_accuracy(prediction, z_next))
            add("top1_next_and_current_states", top1_accuracy(prediction, z_next, extra_negatives=z_state))
            add("loss", fdm_loss(models, state, action, next_state, config.fdm))
        else:
            # The action error, the number ablations are compared by, is over every validation step;
            # the losses need the FDM's horizon ahead, which short validation items may not have.
            horizon = max(config.policy.fdm_horizons) if config.policy.fd_weight > 0 else 1
            steps, persons = split.sample(batch, 1, generator)
            acting = models["policy"] if policy is None else policy
            add("action_error_rad", (acting(split.sim_input[steps, persons]) - split.action[steps, persons]).abs().mean())
            if horizon > 1:
                if not bool((split.steps_left >= horizon).any()):
                    continue
                steps, persons = split.sample(batch, horizon, generator)
            for name, value in policy_losses(models, split, steps, persons, config.policy, acting, generator).items():
                add(f"loss_{name}", value)
    return sums


# ----------------------------------------------------------------------------------------------
# The training loop shared by the stages.


@dataclass
class StageContext:
    config: ReactorTrainingConfig
    data: ReactorData
    models: dict[str, nn.Module]
    log: Callable[[str, float, int], None]
    progress: Callable[[str, int], Callable[[int], None]]
    """progress(stage label, total steps) -> advance(steps)"""
    resume: bool


def run_steps(context: StageContext, label: str, parameters, learning_rate: float, steps: int, loss_fn, partial_path: Path,
              extra_state: Callable[[], dict] | None = None, restore_extra: Callable[[dict], None] | None = None) -> None:  # fmt: skip
    """Adam on loss_fn(generator) -> {"total": ..., ...} for ``steps`` steps, logging every term,
    checkpointing to partial_path (models, optimizer, step, generator) so that a killed run continues."""
    parameters = [p for p in parameters if p.requires_grad]
    optimizer = torch.optim.Adam(parameters, lr=learning_rate)
    generator = torch.Generator(device=context.data.train.state.device).manual_seed(
        context.config.seed * 100_003 + zlib.crc32(label.encode())
    )
    start = 0
    if context.resume and partial_path.is_file():
        partial = load_checkpoint(partial_path, context.data.train.state.device)
        if partial.get("label") == label and partial.get("data_hash") == context.data.data_hash:
            for name, state in partial["models"].items():
                context.models[name].load_state_dict(state)
            optimizer.load_state_dict(partial["optimizer"])
            generator.set_state(partial["generator"])
            start = int(partial["step"])
            if restore_extra is not None:
                restore_extra(partial.get("extra", {}))
    advance = context.progress(label, steps)
    advance(start)
    for step in range(start, steps):
        losses = loss_fn(generator)
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        optimizer.step()
        if step % context.config.log_interval == 0 or step == steps - 1:
            for name, value in losses.items():
                context.log(f"{label}/{name}", float(value.detach()), step)
        if (step + 1) % context.config.checkpoint_interval == 0 and step + 1 < steps:
            save_checkpoint(partial_path, {"label": label, "data_hash": context.data.data_hash, "step": step + 1,
                                           "models": {n: m.state_dict() for n, m in context.models.items()},
                                           "optimizer": optimizer.state_dict(), "generator": generator.get_state(),
                                           "extra": extra_state() if extra_state is not None else {}})  # fmt: skip
        advance(1)
    partial_path.unlink(missing_ok=True)


def _freeze(*modules: nn.Module) -> None:
    for module in modules:
        module.eval()
        module.requires_grad_(False)


def train_vae(context: StageContext) -> dict[str, float]:
    config, train = context.config, context.data.train
    state_vae, action_vae = context.models["state_vae"], context.models["action_vae"]
    state_vae.normalizer.fit(train.state)
    action_vae.normalizer.fit(train.action)
    state_vae.train(), action_vae.train()

    def loss_fn(generator):
        state, action, _ = single_human_batch(train, config.vae.batch_size, generator)
        state_loss, state_terms = state_vae.loss(state, config.vae.kl_weight, generator)
        action_loss, action_terms = action_vae.loss(action, config.vae.kl_weight, generator)
        return {"total": state_loss + action_loss, "state_reconstruction": state_terms["reconstruction"], "state_kl": state_terms["kl"],
                "action_reconstruction": action_terms["reconstruction"], "action_kl": action_terms["kl"]}  # fmt: skip

    run_steps(context, "vae", [*state_vae.parameters(), *action_vae.parameters()], config.vae.learning_rate, config.vae.steps, loss_fn,
              config.out / "vae.partial.pt")  # fmt: skip
    _freeze(state_vae, action_vae)
    return validation_metrics(context.models, context.data.validation, config, "vae")


def train_fdm(context: StageContext) -> dict[str, float]:
    config, train = context.config, context.data.train
    _freeze(context.models["state_vae"], context.models["action_vae"])
    context.models["fdm"].train()

    def loss_fn(generator):
        return {"total": fdm_loss(context.models, *single_human_batch(train, config.fdm.batch_size, generator), config.fdm)}

    run_steps(
        context,
        "fdm",
        context.models["fdm"].parameters(),
        config.fdm.learning_rate,
        config.fdm.steps,
        loss_fn,
        config.out / "fdm.partial.pt",
    )
    _freeze(context.models["fdm"])
    return validation_metrics(context.models, context.data.validation, config, "fdm")


def _policy_horizon(config: PolicyConfig) -> int:
    return max(config.fdm_horizons) if config.fd_weight > 0 else 1


def fit_policy_normalizers(policy: ReactorPolicy, train: ReactorSplit) -> None:
    has_next = train.steps_left >= 1
    policy.input_normalizer.fit(train.sim_input[has_next])
    policy.action_normalizer.fit(train.action)


def train_policy(context: StageContext) -> dict[str, float]:
    config, train = context.config, context.data.train
    _freeze(context.models["state_vae"], context.models["action_vae"], context.models["fdm"])
    policy = context.models["policy"]
    fit_policy_normalizers(policy, train)
    policy.train()
    horizon = _policy_horizon(config.policy)

    def loss_fn(generator):
        steps, persons = train.sample(config.policy.batch_size, horizon, generator)
        return policy_losses(context.models, train, steps, persons, config.policy, generator=generator)

    run_steps(
        context,
        "policy",
        policy.parameters(),
        config.policy.learning_rate,
        config.policy.steps,
        loss_fn,
        config.out / "policy.partial.pt",
    )
    policy.eval()
    return validation_metrics(context.models, context.data.validation, config, "policy")


# ----------------------------------------------------------------------------------------------
# Iterative generalist-specialist learning.


@torch.no_grad()
def window_features(state_vae: VAE, split: ReactorSplit, window_steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Each step's window id (N,) and each window's feature (W, 2 * latent): the mean state
    embedding of both persons over the window (the interaction, not one person's pose)."""
    position = split.step_in_item
    keys = (2 * split.item_index + split.mirrored.long()) * 1_000_000 + position // window_steps
    _, window_of_step = torch.unique(keys, return_inverse=True)
    embedding = state_vae.embed(split.state).flatten(-2)  # (N, 2 * latent)
    windows = int(window_of_step.max()) + 1
    total = torch.zeros(windows, embedding.shape[-1], device=embedding.device).index_add_(0, window_of_step, embedding)
    count = torch.zeros(windows, device=embedding.device).index_add_(
        0, window_of_step, torch.ones_like(window_of_step, dtype=torch.float32)
    )
    return window_of_step, total / count[:, None]


def cluster_windows(features: torch.Tensor, clusters: int, seed: int) -> np.ndarray:
    """k-means labels (W,) of window features; deterministic for a seed."""
    from sklearn.cluster import KMeans

    clusters = min(clusters, features.shape[0])
    return KMeans(n_clusters=clusters, n_init=10, random_state=seed).fit_predict(features.cpu().numpy().astype(np.float64))


def train_igsl(context: StageContext) -> dict[str, float]:
    """IGSL rounds on the policy stage's generalist. Resumable by round and by specialist:
    OUT/igsl/progress.pt holds the generalist after the last finished round, and every finished
    specialist of the running round is in OUT/igsl/roundR/specialistC.pt."""
    config, train = context.config, context.data.train
    models, folder = context.models, config.out / "igsl"
    _freeze(models["state_vae"], models["action_vae"], models["fdm"])
    window_of_step, features = window_features(models["state_vae"], train, config.igsl.window_steps)
    labels = cluster_windows(features, config.igsl.clusters, config.seed)
    cluster_of_step = torch.as_tensor(labels, device=window_of_step.device)[window_of_step]
    _write_clusters(folder / "clusters.json", train, window_of_step, labels)
    horizon = _policy_horizon(config.policy)
    generalist = models["policy"]
    identity = {"data_hash": context.data.data_hash, "config": config.stage_config("igsl")}
    progress = {"round": 0, "best": {"round": 0, "metrics": validation_metrics(models, context.data.validation, config, "policy")},
                "best_state": copy.deepcopy(generalist.state_dict()), "rounds": [], **identity}  # fmt: skip
    progress_path = folder / "progress.pt"
    if context.resume and progress_path.is_file():
        saved = load_checkpoint(progress_path, train.state.device)
        if all(saved.get(k) == v for k, v in identity.items()):
            progress = saved
            generalist.load_state_dict(saved["generalist"])
    context.log("igsl/validation_action_error_rad", progress["best"]["metrics"]["action_error_rad"], 0)
    for round_index in range(progress["round"] + 1, config.igsl.rounds + 1):
        specialists = []
        for cluster in range(int(labels.max()) + 1):
            path = folder / f"round{round_index}" / f"specialist{cluster}.pt"
            specialist = copy.deepcopy(generalist)
            members = cluster_of_step == cluster
            if (
                context.resume
                and path.is_file()
                and load_checkpoint(path, train.state.device).get("data_hash") == identity["data_hash"]
            ):
                specialist.load_state_dict(load_checkpoint(path, train.state.device)["models"]["policy"])
            elif (members & (train.steps_left >= horizon)).any():  # else: too-short windows only, the generalist stands in

                def specialist_loss(generator, specialist=specialist, members=members):
                    steps, persons = train.sample(config.policy.batch_size, horizon, generator, allowed=members)
                    return policy_losses(models, train, steps, persons, config.policy, specialist, generator)

                specialist.train()
                models["specialist"] = specialist  # checkpointed with the others while it trains
                run_steps(context, f"igsl/round{round_index}/specialist{cluster}", specialist.parameters(), config.igsl.learning_rate,
                          config.igsl.specialist_steps, specialist_loss, folder / "specialist.partial.pt")  # fmt: skip
                del models["specialist"]
                save_checkpoint(path, {"data_hash": identity["data_hash"], "models": {"policy": specialist.state_dict()}})
            specialists.append(specialist.eval())
        generalist.train()

        def distill_loss(generator, specialists=specialists):
            # Each specialist labels its own cluster's states; the generalist matches the labels
            # in normalised action units.
            steps, persons = train.sample(config.policy.batch_size, 1, generator)
            inputs = train.sim_input[steps, persons]
            with torch.no_grad():
                target = torch.zeros(inputs.shape[0], NUM_ACTIONS, device=inputs.device)
                for cluster, specialist in enumerate(specialists):  # over clusters, not environments
                    chosen = cluster_of_step[steps] == cluster
                    target[chosen] = specialist.normalized_mean(inputs[chosen])
            distill = (generalist.normalized_mean(inputs) - target).pow(2).mean()
            return {"total": distill, "distill": distill}

        run_steps(context, f"igsl/round{round_index}/distill", generalist.parameters(), config.igsl.learning_rate, config.igsl.distill_steps,
                  distill_loss, folder / "distill.partial.pt")  # fmt: skip
        generalist.eval()
        metrics = validation_metrics(models, context.data.validation, config, "policy")
        context.log("igsl/validation_action_error_rad", metrics["action_error_rad"], round_index)
        progress["rounds"].append({"round": round_index, **metrics})
        if metrics["action_error_rad"] < progress["best"]["metrics"]["action_error_rad"]:
            progress["best"] = {"round": round_index, "metrics": metrics}
            progress["best_state"] = copy.deepcopy(generalist.state_dict())
        progress["round"] = round_index
        save_checkpoint(progress_path, {**progress, "generalist": generalist.state_dict()})
    # The reactor is the best generalist by validation action error (round 0: the policy stage's).
    generalist.load_state_dict(progress["best_state"])
    return {
        "best_round": progress["best"]["round"],
        **progress["best"]["metrics"],
        "rounds": progress["rounds"],
        "clusters": int(labels.max()) + 1,
    }


def _write_clusters(path: Path, split: ReactorSplit, window_of_step: torch.Tensor, labels: np.ndarray) -> None:
    """clusters.json: per cluster, its windows as (clip, item, mirrored, first step of the window in the item)."""
    first = torch.ones_like(window_of_step, dtype=torch.bool)
    first[1:] = window_of_step[1:] != window_of_step[:-1]
    rows = first.nonzero().squeeze(-1).tolist()
    positions = split.step_in_item
    members: dict[int, list] = {}
    for row in rows:
        window = int(window_of_step[row])
        members.setdefault(int(labels[window]), []).append({"clip": split.clips[int(split.clip_index[row])], "item": int(split.item_index[row]),
                                                             "mirrored": bool(split.mirrored[row]),
                                                             "start_step": int(positions[row])})  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps({str(k): members[k] for k in sorted(members)}, indent=1) + "\n")


# ----------------------------------------------------------------------------------------------
# The whole run.

STAGE_FUNCTIONS = {"vae": train_vae, "fdm": train_fdm, "policy": train_policy, "igsl": train_igsl}
STAGE_MODELS = {"vae": ("state_vae", "action_vae"), "fdm": ("state_vae", "action_vae", "fdm"),
                "policy": ("state_vae", "action_vae", "fdm", "policy"), "igsl": ("state_vae", "action_vae", "fdm", "policy")}  # fmt: skip


def _stage_checkpoint_matches(
    path: Path, stage: str, config: ReactorTrainingConfig, data_hash: str, upstream: str | None
) -> dict | None:
    """The finished stage's checkpoint if it is of this config and data and was trained on top of
    the upstream stage's checkpoint ``upstream`` (a retrained VAE makes the FDM after it stale)."""
    if not path.is_file():
        return None
    payload = load_checkpoint(path)
    same = (payload.get("stage"), payload.get("data_hash"), payload.get("config"), payload.get("upstream")) == (
        stage,
        data_hash,
        config.stage_config(stage),
        upstream,
    )
    return payload if same else None


def train_reactor(config: ReactorTrainingConfig, stages: tuple[str, ...] = STAGES, resume: bool = False, log_writer=None,
                  progress: Callable[[str, int], Callable[[int], None]] | None = None) -> dict:  # fmt: skip
    """Run ``stages`` (all of them, or one) into config.out; the stages before come from their
    checkpoints there. Returns {stage: validation metrics}; writes OUT/metrics.json and, after the
    policy or IGSL stage, OUT/reactor.pt."""
    config.check()
    if tuple(stages) != STAGES and (len(stages) != 1 or stages[0] not in STAGES):
        raise ValueError(f"stages: one of {', '.join(STAGES)}, or all of them; got {stages}")
    existing = sorted(p.name for p in config.out.glob("*.pt")) if config.out.is_dir() else []
    if existing and not resume and tuple(stages) == STAGES:
        raise FileExistsError(
            f"{config.out} holds checkpoints ({', '.join(existing)}): pass --resume to continue, or another --out"
        )
    torch.manual_seed(config.seed)
    data = load_reactor_data(config.demos, config.data, config.device)
    models = {name: model.to(config.device) for name, model in build_models(config).items()}
    log = (lambda tag, value, step: log_writer.add_scalar(tag, value, step)) if log_writer is not None else (lambda *_: None)
    progress = progress or (lambda label, total: lambda steps: None)
    context = StageContext(config, data, models, log, progress, resume)
    metrics_path = config.out / "metrics.json"
    results: dict = {}
    upstream = None
    for stage in STAGES[: STAGES.index(stages[-1]) + 1]:
        path = config.out / f"{stage}.pt"
        finished = _stage_checkpoint_matches(path, stage, config, data.data_hash, upstream)
        wanted = stage in stages
        if finished is not None and (resume or not wanted):
            for name in STAGE_MODELS[stage]:
                models[name].load_state_dict(finished["models"][name])
            results[stage], upstream = finished["metrics"], finished["id"]
            continue
        if not wanted:
            raise ReactorCheckpointError(
                f"{path}: missing, or of another config, data or earlier stage: run --stage {stage} first (or --stage all)"
            )
        metrics = STAGE_FUNCTIONS[stage](context)
        for name, value in metrics.items():
            if isinstance(value, (int, float)):
                log(f"validation/{stage}/{name}", float(value), 0)
        stage_id = uuid.uuid4().hex
        save_checkpoint(path, {"stage": stage, "id": stage_id, "upstream": upstream, "config": config.stage_config(stage), "data_hash": data.data_hash,
                               "metrics": metrics, "models": {name: models[name].state_dict() for name in STAGE_MODELS[stage]}})  # fmt: skip
        results[stage], upstream = metrics, stage_id
        atomic_write_text(metrics_path, json.dumps(results, indent=2) + "\n")
    last = stages[-1]
    if last in ("policy", "igsl"):
        save_checkpoint(config.out / "reactor.pt", {"stage": last, "id": upstream, "config": config.stage_config(last), "data_hash": data.data_hash,
                                                    "metrics": results[last], "models": {"policy": models["policy"].state_dict()}})  # fmt: skip
    atomic_write_text(metrics_path, json.dumps(results, indent=2) + "\n")
    return results
