"""The reactor's networks: state and action VAEs, the latent forward dynamics model, the policy.

All take and give normalised features (see ``Normalizer``): a model's normaliser is fitted on
the training split once and travels in its state dict, so a checkpoint maps raw states and PD
targets by itself.
"""

from __future__ import annotations

import math

import torch
from torch import nn

INPUT_CLIP = 5.0
"""the policy's normalised inputs are clipped to +-this"""


class Normalizer(nn.Module):
    """Per-feature standardisation with statistics fitted once (not a running estimate)."""

    def __init__(self, size: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))

    @torch.no_grad()
    def fit(self, samples: torch.Tensor, min_std: float = 1e-3) -> Normalizer:
        """samples (N, size); features that never change keep a unit scale."""
        flat = samples.reshape(-1, self.mean.shape[0])
        self.mean.copy_(flat.mean(0))
        self.std.copy_(flat.std(0).clamp_min(min_std))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def inverse(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean


def mlp(inputs: int, hidden: tuple[int, ...], outputs: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(inputs, width), nn.SiLU()]
        inputs = width
    layers.append(nn.Linear(inputs, outputs))
    return nn.Sequential(*layers)


class VAE(nn.Module):
    """Gaussian VAE of one feature vector (a human's state, or its 69 PD targets).

    encode: x (..., features) raw -> mu, log_var (..., latent); the embedding the losses use is mu.
    decode: z (..., latent) -> x (..., features) raw.
    """

    def __init__(self, features: int, latent: int, hidden: tuple[int, ...] = (512, 512)):
        super().__init__()
        self.features, self.latent = features, latent
        self.normalizer = Normalizer(features)
        self.encoder = mlp(features, hidden, 2 * latent)
        self.decoder = mlp(latent, tuple(reversed(hidden)), features)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_var = self.encoder(self.normalizer(x)).chunk(2, dim=-1)
        return mu, log_var.clamp(-10.0, 5.0)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """The latent mean (..., latent): E_s / E_a of the paper."""
        return self.encode(x)[0]

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.normalizer.inverse(self.decoder(z))

    def loss(
        self, x: torch.Tensor, kl_weight: float, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Reconstruction (mean squared, normalised units) + kl_weight * KL to N(0, I); the
        latent draw comes from ``generator`` (a resumed run continues its random stream)."""
        mu, log_var = self.encode(x)
        noise = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        z = mu + noise * torch.exp(0.5 * log_var)
        reconstruction = (self.decoder(z) - self.normalizer(x)).pow(2).mean()
        kl = (-0.5 * (1.0 + log_var - mu.pow(2) - log_var.exp()).sum(-1)).mean()
        return reconstruction + kl_weight * kl, {"reconstruction": reconstruction.detach(), "kl": kl.detach()}


class ForwardDynamics(nn.Module):
    """F(z_s_t, z_a_t) -> z_s_t+1 for one human, in the VAEs' latent spaces (paper's FDM).

    state_latent (..., S), action_latent (..., A) -> next state latent (..., S), as a residual on
    z_s_t: most of a 1/30 s step is no change.
    """

    def __init__(self, state_latent: int, action_latent: int, hidden: tuple[int, ...] = (512, 512)):
        super().__init__()
        self.net = mlp(state_latent + action_latent, hidden, state_latent)

    def forward(self, state_latent: torch.Tensor, action_latent: torch.Tensor) -> torch.Tensor:
        return state_latent + self.net(torch.cat([state_latent, action_latent], dim=-1))


class ReactorPolicy(nn.Module):
    """pi(a | s_sim): a Gaussian over the reactor's 69 PD targets.

    s_sim (..., 3 * state features) raw: the actor now, the reactor now, the actor next, in the
    reactor's frame -> action mean (..., 69) raw (rad). The std is state-independent and lives in
    normalised action units.
    """

    def __init__(self, input_features: int, actions: int, hidden: tuple[int, ...] = (1024, 512), init_std: float = 0.3):
        super().__init__()
        self.input_normalizer = Normalizer(input_features)
        self.action_normalizer = Normalizer(actions)
        self.net = mlp(input_features, hidden, actions)
        self.log_std = nn.Parameter(torch.full((actions,), math.log(init_std)))

    def normalized_mean(self, s_sim: torch.Tensor) -> torch.Tensor:
        # Clipped, as rsl-rl clips observations: a feature that barely varied in the demos (its
        # std near the floor) would otherwise reach thousands of units on a new motion.
        return self.net(self.input_normalizer(s_sim).clamp(-INPUT_CLIP, INPUT_CLIP))

    def forward(self, s_sim: torch.Tensor) -> torch.Tensor:
        """The mean action (..., 69), rad: what the reactor applies when acting deterministically."""
        return self.action_normalizer.inverse(self.normalized_mean(s_sim))

    def sample(self, s_sim: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """A reparameterised draw (..., 69), rad: gradients flow through it into the mean and std."""
        mean = self.normalized_mean(s_sim)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return self.action_normalizer.inverse(mean + noise * self.log_std.exp())
