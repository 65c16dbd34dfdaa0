"""Index tensors that live on the device, made once.

Indexing a CUDA tensor with a Python list or tuple first copies the list to the device, and a copy
from pageable host memory waits for the stream to drain: one such index in a step path stops the
host from queueing the next step while the device works.
"""

from __future__ import annotations

import functools

import torch


@functools.cache
def device_indices(indices: tuple[int, ...], device: torch.device | str) -> torch.Tensor:
    """(len(indices),) int64 tensor of ``indices`` on ``device``, the same tensor on every call, so
    never write into it. Made outside inference mode, so that autograd may save it (indexing saves
    its index for backward)."""
    with torch.inference_mode(False):
        return torch.tensor(indices, dtype=torch.long, device=device)
