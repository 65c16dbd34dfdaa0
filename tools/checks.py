"""Argument checks that every command runs before any work starts and before any output exists."""

from __future__ import annotations

from pathlib import Path


def at_least(option: str, value: float | None, lowest: float) -> None:
    if value is not None and value < lowest:
        raise ValueError(f"{option} must be at least {lowest:g}, got {value:g}")


def positive(option: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise ValueError(f"{option} must be positive, got {value:g}")


def existing_file(option: str, path: Path | None) -> None:
    if path is None:
        return
    if not path.exists():
        raise FileNotFoundError(f"{option} {path}: no such file")
    if not path.is_file():
        raise IsADirectoryError(f"{option} {path}: not a file")


def existing_dir(option: str, path: Path | None) -> None:
    if path is None:
        return
    if not path.exists():
        raise FileNotFoundError(f"{option} {path}: no such folder")
    if not path.is_dir():
        raise NotADirectoryError(f"{option} {path}: not a folder")


def usable_device(option: str, name: str) -> None:
    """A Warp/torch device name this machine can run on: cpu, cuda or cuda:N."""
    import torch

    base, _, index = name.partition(":")
    if base not in ("cpu", "cuda") or (index and not index.isdigit()) or (base == "cpu" and index):
        raise ValueError(f"{option} {name!r}: not a device (cpu, cuda or cuda:N)")
    if base == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"{option} {name}: this machine has no CUDA device")
        if index and int(index) >= torch.cuda.device_count():
            raise ValueError(f"{option} {name}: this machine has {torch.cuda.device_count()} CUDA devices")
