"""Turn a training result into a release file: model weights only, cast to fp16 (or bf16 / fp32), as safetensors.

    python -m las2.train.release runs/default-s-stage3/last.safetensors las2/assets/las2_s.safetensors \\
        --model las2-s --meta stages=1,2,3 --meta source=las2:default-s-stage3

The input is anything :func:`las2.train.checkpoint.read_model_state` reads (``last.pt``, ``.safetensors``,
``.pth``). Floating-point tensors are cast (BatchNorm running statistics included; integer buffers such as
``num_batches_tracked`` are kept). The model is built and the weights loaded strictly before writing, so a
release always loads. Metadata (strings) records the model name, dtype and the ``--meta`` pairs.

``--ema`` releases the weight average a run kept (``ema.decay`` > 0) from its ``.pt`` checkpoint(s).
``--average CKPT`` (repeatable) releases the mean of the source and those checkpoints of the same model, e.g.
the last periodic checkpoints of a run (uniform weight averaging; floating tensors are averaged in float32,
BatchNorm running statistics included; integer buffers are the source's):

    python -m las2.train.release runs/r/step-00008500.pt OUT.safetensors --model las2-s \\
        --average runs/r/step-00008000.pt --average runs/r/step-00007500.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

DTYPES = {"float16": torch.float16, "fp16": torch.float16, "bfloat16": torch.bfloat16, "bf16": torch.bfloat16,
          "float32": torch.float32, "fp32": torch.float32}  # fmt: skip


def average_states(states: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The uniform mean of state dicts with the same keys and shapes.

    Floating tensors are averaged in float32 (and returned as float32); other tensors (e.g. BatchNorm's
    ``num_batches_tracked``) are taken from the first state. Raises ValueError on differing keys or shapes.
    """
    if not states:
        raise ValueError("average_states needs at least one state dict")
    first = states[0]
    for other in states[1:]:
        if other.keys() != first.keys():
            missing = sorted(set(first) ^ set(other))[:3]
            raise ValueError(f"the checkpoints to average hold different tensors (e.g. {missing})")
    mean: dict[str, torch.Tensor] = {}
    for key, value in first.items():
        if not value.is_floating_point():
            mean[key] = value
            continue
        total = torch.zeros(value.shape, dtype=torch.float32)
        for state in states:
            if state[key].shape != value.shape:
                raise ValueError(f"{key}: shapes {tuple(value.shape)} and {tuple(state[key].shape)} differ")
            total += state[key].float()
        mean[key] = total / len(states)
    return mean


def release_weights(
    source: str | Path,
    destination: str | Path,
    model_name: str,
    dtype: str = "float16",
    metadata: dict[str, str] | None = None,
    average: list[str | Path] | None = None,
    ema: bool = False,
) -> dict[str, object]:
    """Write ``source``'s model weights to ``destination`` cast to ``dtype``; returns a summary dict
    (``parameters``, ``bytes``, ``max_abs_rounding`` = largest |w − cast(w)| over the floating tensors).

    ``average``: further checkpoints of the same model; the release is then the uniform mean of ``source`` and
    them (:func:`average_states`), and the metadata records how many were averaged. ``ema``: take the weight
    average stored in each ``las2 train`` checkpoint (``ema.decay`` > 0) instead of its model.
    """
    import las2
    from las2.train.checkpoint import read_model_state, save_weights_atomic

    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    target = DTYPES[dtype]
    state = read_model_state(source, ema=ema)
    if ema:
        metadata = {"weights": "ema", **(metadata or {})}
    if average:
        state = average_states([state, *(read_model_state(path, ema=ema) for path in average)])
        metadata = {"averaged_checkpoints": str(1 + len(average)), **(metadata or {})}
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
    from las2.models.registry import list_models

    parser.add_argument("--model", required=True, help=f"the model the checkpoint holds: {', '.join(list_models())}")
    parser.add_argument("--dtype", default="float16", choices=sorted(DTYPES))
    parser.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE", help="metadata (repeatable)")
    parser.add_argument(
        "--average", action="append", default=[], type=Path, metavar="CKPT",
        help="also average this checkpoint of the same model into the release (repeatable)",
    )  # fmt: skip
    parser.add_argument("--ema", action="store_true", help="release the weight average stored in the checkpoint(s)")
    args = parser.parse_args(argv)
    metadata = {}
    for item in args.meta:
        key, sep, value = item.partition("=")
        if not sep or not key:
            parser.error(f"--meta expects KEY=VALUE, got {item!r}")
        metadata[key] = value
    summary = release_weights(args.source, args.destination, args.model, args.dtype, metadata, args.average, args.ema)
    averaged = ", the weight average" if args.ema else ""
    averaged += f", the mean of {1 + len(args.average)} checkpoints" if args.average else ""
    print(
        f"wrote {args.destination}: {summary['bytes'] / 1e6:.1f} MB, {summary['parameters']:,} parameters"
        f"{averaged}, max rounding {summary['max_abs_rounding']:.2e}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
