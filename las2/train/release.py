"""Turn a training result into a release file: model weights only, cast to fp16 (or bf16 / fp32), as safetensors.

    python -m las2.train.release runs/default-s-stage3/last.safetensors las2/assets/las2_s.safetensors \\
        --model las2-s --meta stages=1,2,3 --meta source=las2:default-s-stage3

The input is anything :func:`las2.train.checkpoint.read_model_state` reads (``last.pt``, ``.safetensors``,
``.pth``). Floating-point tensors are cast (BatchNorm running statistics included; integer buffers such as
``num_batches_tracked`` are kept). The model is built and the weights loaded strictly before writing, so a
release always loads. Metadata (strings) records the model name, dtype and the ``--meta`` pairs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

DTYPES = {"float16": torch.float16, "fp16": torch.float16, "bfloat16": torch.bfloat16, "bf16": torch.bfloat16,
          "float32": torch.float32, "fp32": torch.float32}  # fmt: skip


def release_weights(
    source: str | Path,
    destination: str | Path,
    model_name: str,
    dtype: str = "float16",
    metadata: dict[str, str] | None = None,
) -> dict[str, object]:
    """Write ``source``'s model weights to ``destination`` cast to ``dtype``; returns a summary dict
    (``parameters``, ``bytes``, ``max_abs_rounding`` = largest |w − cast(w)| over the floating tensors)."""
    import las2
    from las2.train.checkpoint import read_model_state, save_weights_atomic

    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    target = DTYPES[dtype]
    state = read_model_state(source)
    las2.create_model(model_name, weights=state)  # strict load: refuse a release that would not load
    cast, worst = {}, 0.0
    for key, value in state.items():
        if value.is_floating_point():
            converted = value.to(target)
            worst = max(worst, float((converted.float() - value.float()).abs().max()) if value.numel() else 0.0)
            cast[key] = converted
        else:
            cast[key] = value
    meta = {"model": model_name, "dtype": str(target).replace("torch.", ""), **(metadata or {})}
    save_weights_atomic(cast, destination, meta)
    params = sum(v.numel() for k, v in state.items() if v.is_floating_point() and "running_" not in k)
    return {"parameters": params, "bytes": Path(destination).stat().st_size, "max_abs_rounding": worst}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("destination", type=Path)
    parser.add_argument("--model", required=True, help="las2-s, las2-m, las2-l or las2-h")
    parser.add_argument("--dtype", default="float16", choices=sorted(DTYPES))
    parser.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE", help="metadata (repeatable)")
    args = parser.parse_args(argv)
    metadata = {}
    for item in args.meta:
        key, sep, value = item.partition("=")
        if not sep or not key:
            parser.error(f"--meta expects KEY=VALUE, got {item!r}")
        metadata[key] = value
    summary = release_weights(args.source, args.destination, args.model, args.dtype, metadata)
    print(
        f"wrote {args.destination}: {summary['bytes'] / 1e6:.1f} MB, {summary['parameters']:,} parameters, "
        f"max rounding {summary['max_abs_rounding']:.2e}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
