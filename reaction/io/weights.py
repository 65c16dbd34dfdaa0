"""Model files: a dict with a "format" key, written atomically and read with weights_only=True."""

from __future__ import annotations

import os
from pathlib import Path

import torch


def save_weights(path: str | os.PathLike, payload: dict) -> Path:
    """torch.save ``payload`` to ``path`` through a temporary file: a killed job leaves the old file or none."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    torch.save(payload, temporary)
    temporary.replace(path)
    return path


def load_weights(
    path: str | os.PathLike, file_format: str, what: str, device: str | torch.device = "cpu", error: type[Exception] = ValueError
) -> dict:
    """The payload of a file written by save_weights with ``payload["format"] == file_format``;
    ``error`` naming ``what`` the file should have been, for anything else."""
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as reason:  # truncated, empty or foreign files raise several kinds
        raise error(f"{path}: not a readable {what} ({type(reason).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != file_format:
        raise error(f"{path}: not a {what} of format {file_format}")
    return payload
