"""ONNX export of a policy network (deterministic actions), checked against Torch on export.

The file maps one float32 input (batch, features) to one output (batch, actions), with a dynamic
batch axis. Requires the ``export`` extra (onnx, onnxscript; onnxruntime for the check).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn


def export_onnx(
    module: nn.Module,
    input_features: int,
    out: str | os.PathLike,
    input_name: str,
    output_name: str,
    check_inputs: torch.Tensor | None = None,
) -> tuple[Path, float]:
    """Write ``module`` (eval mode, on the CPU) to ``out`` atomically; returns the path and the
    largest difference between ONNX Runtime's and Torch's outputs on ``check_inputs`` (batch,
    features), by default standard normal draws."""
    try:
        import onnxruntime
    except ImportError as error:
        raise RuntimeError("ONNX export needs onnx, onnxscript and onnxruntime: pip install -e '.[export]'") from error
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    module = module.cpu().eval()
    example = torch.zeros(1, input_features)
    temporary = out.with_name(out.name + ".tmp")
    torch.onnx.export(module, (example,), str(temporary), input_names=[input_name], output_names=[output_name],
                      dynamic_axes={input_name: {0: "batch"}, output_name: {0: "batch"}}, opset_version=18, dynamo=False)  # fmt: skip
    session = onnxruntime.InferenceSession(str(temporary), providers=["CPUExecutionProvider"])
    inputs = (
        torch.randn(8, input_features, generator=torch.Generator().manual_seed(0))
        if check_inputs is None
        else check_inputs.float().cpu()
    )
    with torch.no_grad():
        expected = module(inputs).numpy()
    got = session.run([output_name], {input_name: inputs.numpy()})[0]
    temporary.replace(out)
    return out, float(abs(got - expected).max())
