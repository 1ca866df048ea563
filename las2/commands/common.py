"""Options and helpers shared by several sub-commands."""

from __future__ import annotations

import argparse
import contextlib
import glob
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

from las2.errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".webp")


def add_model_arguments(parser: argparse.ArgumentParser, default_model: str | None = None) -> None:
    """--model, --weights, --device, --iters, --threads."""
    parser.add_argument(
        "--model",
        default=default_model,
        help="las2-s, las2-m, las2-l, las2-h or sgbm (default: the model whose trained weights ship with las2, "
        "else las2-m)",
    )
    parser.add_argument(
        "--weights",
        default="default",
        help="checkpoint (.safetensors or .pth, e.g. the official LAS2_M.pth), 'hf:<owner>/<repo>/<file>', "
        "'default' (shipped weights) or 'random'",
    )
    parser.add_argument("--device", default="auto", help="cpu, cuda, cuda:N or auto (default: auto)")
    parser.add_argument("--iters", type=int, default=None, help="LAS2-H refinement iterations (default 4)")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads for torch (default: torch's choice)")
    parser.add_argument(
        "--optimize",
        action="store_true",
        help="use the inference-only fast path (BatchNorm folded, channels-last; same outputs within 1e-4 px)",
    )
    parser.add_argument(
        "--precision",
        choices=("fp32", "bf16"),
        default="fp32",
        help="bf16: with --optimize, bfloat16 weights on oneDNN/AMX kernels (~2x faster on CPUs with AMX, "
        "disparity within 0.01 px EPE of fp32); without it, bf16 autocast. Falls back to fp32 with a warning "
        "where the CPU has no native bf16 (default: fp32)",
    )


def build_matcher(args: argparse.Namespace):
    """A :class:`las2.StereoMatcher` (or ONNX matcher) from the common options."""
    from las2.api import StereoMatcher
    from las2.models.pretrained import default_model

    onnx_path = getattr(args, "onnx", None)
    precision = getattr(args, "precision", "fp32")
    if onnx_path:
        from las2.deploy.onnx import OnnxMatcher

        if precision != "fp32":
            raise InputError("--precision applies to PyTorch models; an ONNX graph runs in its own precision")
        return OnnxMatcher(onnx_path, threads=args.threads)
    model = args.model or default_model()
    weights = None if args.weights in ("random", "none") else args.weights
    with warnings_as_lines():
        return StereoMatcher(
            model,
            weights=weights,
            device=args.device,
            iters=args.iters,
            threads=args.threads,
            optimize=getattr(args, "optimize", False),
            precision=precision,
        )


@contextlib.contextmanager
def warnings_as_lines() -> Iterator[None]:
    """Print las2's precision fallback warnings as one ``las2: warning: …`` line each on stderr."""
    from las2.deploy.precision import PrecisionFallbackWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrecisionFallbackWarning)
        try:
            yield
        finally:
            for record in caught:
                if issubclass(record.category, PrecisionFallbackWarning):
                    print(f"las2: warning: {record.message}", file=sys.stderr)
                else:
                    warnings.warn_explicit(record.message, record.category, record.filename, record.lineno)


def _expand(spec: str) -> list[Path]:
    if any(ch in spec for ch in "*?["):
        return [Path(p) for p in sorted(glob.glob(spec)) if Path(p).is_file()]
    path = Path(spec)
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    return [path]


def resolve_pairs(left: str, right: str) -> list[tuple[Path, Path]]:
    """Pair up left/right inputs: two files, two directories (matched by file name) or two globs (sorted)."""
    if Path(left).is_dir() != Path(right).is_dir():
        raise InputError("LEFT and RIGHT must both be files, both directories or both globs")
    if Path(left).is_dir():
        lefts = _expand(left)
        if not lefts:
            raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {left}")
        pairs = []
        for lp in lefts:
            rp = Path(right) / lp.name
            if not rp.is_file():
                raise InputError(f"{lp.name} is in {left} but not in {right}: pairs are matched by file name")
            pairs.append((lp, rp))
        return pairs
    lefts, rights = _expand(left), _expand(right)
    if not lefts or not rights:
        raise InputError(f"no files match {left if not lefts else right}")
    if len(lefts) != len(rights):
        raise InputError(f"{len(lefts)} left images but {len(rights)} right images")
    for p in lefts + rights:
        if not p.exists():
            raise InputError(f"no such file: {p}")
    return list(zip(lefts, rights, strict=True))


def output_names(pairs: list[tuple[Path, Path]]) -> list[str]:
    """Output stem per pair: the left file's stem, prefixed by its folder when stems collide (im0, im0, ...)."""
    stems = [lp.stem for lp, _ in pairs]
    if len(set(stems)) == len(stems):
        return stems
    names = [f"{lp.parent.name}_{lp.stem}" for lp, _ in pairs]
    if len(set(names)) != len(names):
        names = [f"{i:05d}_{lp.stem}" for i, (lp, _) in enumerate(pairs)]
    return names
