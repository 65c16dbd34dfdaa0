"""Losses of the reactor's learning: the paper's InfoNCE and its L2 ablation.

InfoNCE (paper, "Forward Dynamics Model Training", Eq. for L_f; and L_bc, L_fd of the policy):
for prediction i of a batch, the logits are the cosine similarities to every candidate divided by
the temperature tau, and the loss is the cross-entropy of picking candidate i, the positive. The
candidates are the batch's positives (sample j's positive is a negative for i != j) followed by
any extra negatives (the FDM adds the batch's current states, so that "no change" is never the
right answer).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

TEMPERATURE = 0.07
"""the paper's tau"""


def cosine_logits(prediction: torch.Tensor, candidates: torch.Tensor, temperature: float = TEMPERATURE) -> torch.Tensor:
    """(N, C) cosine similarities of prediction (N, Z) to candidates (C, Z), over tau."""
    return F.normalize(prediction, dim=-1) @ F.normalize(candidates, dim=-1).T / temperature


def info_nce(
    prediction: torch.Tensor,
    positive: torch.Tensor,
    extra_negatives: torch.Tensor | None = None,
    temperature: float = TEMPERATURE,
) -> torch.Tensor:
    """Mean InfoNCE of predictions (N, Z) against their positives (N, Z); every other positive,
    and every row of extra_negatives (M, Z), is a negative. Returns a scalar."""
    candidates = positive if extra_negatives is None else torch.cat([positive, extra_negatives], dim=0)
    logits = cosine_logits(prediction, candidates, temperature)
    return F.cross_entropy(logits, torch.arange(prediction.shape[0], device=prediction.device))


def top1_accuracy(prediction: torch.Tensor, positive: torch.Tensor, extra_negatives: torch.Tensor | None = None) -> torch.Tensor:
    """Share of predictions (N, Z) whose most similar candidate is their own positive."""
    candidates = positive if extra_negatives is None else torch.cat([positive, extra_negatives], dim=0)
    best = cosine_logits(prediction, candidates, 1.0).argmax(-1)
    return (best == torch.arange(prediction.shape[0], device=prediction.device)).float().mean()


def latent_l2(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The ablation of the contrastive losses: mean squared distance (N, Z) -> scalar."""
    return (prediction - target).pow(2).sum(-1).mean()
