"""Options and helpers shared by several sub-commands."""

from __future__ import annotations

import argparse
import glob
from pathlib import Path
from typing import Any

from las2.errors import InputError
from las2.inference.image_input import IMAGE_SUFFIXES

# Upper bounds of size-like options: generous for real use, small enough that a typo fails fast instead of
# exhausting memory or time.
MAX_THREADS = 1024
MAX_ITERS = 64
MAX_DISPARITY = 1024.0  # px: eval's scoring threshold and SGBM search range

MODELS = "{models}"
"""Placeholder in an option's help for the registered networks' names (:func:`model_names`)."""
MATCHERS = "{matchers}"
"""Placeholder for the networks' names and the classical matchers' (``sgbm``)."""


def model_names(classical: bool = False) -> list[str]:
    """The registered networks (:func:`las2.models.registry.list_models`; feed-forward by size, then iterative),
    and with ``classical`` the classical matchers (:data:`las2.inference.classical.CLASSICAL`)."""
    from las2.inference.classical import CLASSICAL
    from las2.models.records import all_records

    records = sorted(all_records(), key=lambda r: (r.iterative, r.agg_blocks or 0, r.name))
    return [r.name for r in records] + (list(CLASSICAL) if classical else [])


def names_text(names: list[str], last: str = "or") -> str:
    """``["a", "b", "c"]`` → ``"a, b or c"``."""
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} {last} {names[-1]}"


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The commands' help formatter: fills :data:`MODELS` and :data:`MATCHERS` in option help from the model
    registry when the help is printed, so that parsing a command line imports no model code (nor torch)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = super()._get_help_string(action)
        if text and (MODELS in text or MATCHERS in text):
            text = text.replace(MODELS, names_text(model_names())).replace(
                MATCHERS, names_text(model_names(classical=True))
            )
        return text


def check_number(
    value: float | None,
    flag: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    unit: str = "",
) -> float | None:
    """Refuse a numeric option outside its range with one clear :class:`InputError`; None passes through.

    ``gt``/``ge`` are the exclusive/inclusive lower bound, ``le`` the inclusive upper bound; NaN and infinities
    are always refused. Returns ``value`` unchanged.
    """
    import math

    if value is None:
        return None

    def show(x: float) -> str:
        return str(int(x)) if math.isfinite(x) and float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"

    suffix = f" {unit}" if unit else ""
    if ge is not None and le is not None:
        wanted = f"between {show(ge)} and {show(le)}"
    else:
        parts = [f"{op} {show(b)}" for op, b in ((">", gt), (">=", ge), ("<=", le)) if b is not None]
        wanted = " and ".join(parts) or "finite"
    ok = math.isfinite(value) and (gt is None or value > gt) and (ge is None or value >= ge)
    ok = ok and (le is None or value <= le)
    if not ok:
        raise InputError(f"{flag} must be {wanted}{suffix}, got {show(value)}")
    return value


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask, ``os.sched_getaffinity``; where the system has
    none, ``os.cpu_count()``)."""
    import os

    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


_warned_threads: set[tuple[int, int]] = set()  # (threads, cores) pairs already warned about in this process


def warn_threads_above_cores(threads: int | None) -> bool:
    """Warn once per process when ``--threads`` asks for more threads than :func:`usable_cores`, naming both
    numbers (extra threads only wait for the cores the others hold). Returns whether the count exceeds them."""
    import warnings

    cores = usable_cores()
    if threads is None or threads <= cores:
        return False
    if (threads, cores) not in _warned_threads:
        _warned_threads.add((threads, cores))
        warnings.warn(
            f"--threads {threads} is more than the {cores} CPU core(s) this process can use; the extra threads "
            f"only wait for the busy ones and make inference slower: use --threads {cores} or fewer",
            stacklevel=2,
        )
    return True


def check_model_options(args: argparse.Namespace) -> None:
    """Bounds of --threads and --iters, and no --weights for SGBM (shared by every command with model options).

    ``--threads``: at least 1 everywhere (0 is refused, as by ``las2 bench``; leave the option out for torch's
    own choice); more than the usable cores is allowed with one warning (:func:`warn_threads_above_cores`).
    """
    check_number(getattr(args, "threads", None), "--threads", ge=1, le=MAX_THREADS)
    warn_threads_above_cores(getattr(args, "threads", None))
    check_number(getattr(args, "iters", None), "--iters", ge=1, le=MAX_ITERS)
    from las2.inference.classical import is_classical
    from las2.weights_spec import weights_spec

    model, weights = getattr(args, "model", None), getattr(args, "weights", None)
    if is_classical(model) and weights_spec(weights) not in ("default", None):
        raise InputError(f"--model {model} is a classical matcher without weights; drop --weights {weights}")


def prepare_output_dir(path: str | Path, flag: str = "-o") -> Path:
    """Make sure ``path`` is (or can become) a writable directory, before any model is loaded.

    Creates it (with parents), writes and removes a probe file, then removes the folders it created (the
    writers create them again): nothing is left behind. One :class:`InputError` naming the directory and the
    reason otherwise (a file of that name exists, permission denied, read-only or pseudo file system).
    """
    import tempfile

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"{flag} {out} exists and is not a directory; choose another output directory")
    created = [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"cannot write to the output directory {out}: {reason}") from None
    finally:
        for folder in created:  # deepest first
            try:
                folder.rmdir()
            except OSError:
                pass
    return out


def prepare_output_file(path: str | Path, flag: str = "-o") -> Path:
    """Check, before the expensive work, that ``path`` can be written as a file (its folder is created)."""
    out = Path(path)
    if out.is_dir():
        raise InputError(f"{flag} {out} is a directory; give a file name")
    prepare_output_dir(out.parent if str(out.parent) else Path("."), flag=f"the folder of {flag}")
    return out


def add_model_arguments(parser: argparse.ArgumentParser, default_model: str | None = None) -> None:
    """--model, --weights, --device, --iters, --threads, --optimize / --no-optimize, --precision, --compile."""
    parser.add_argument(
        "--model",
        default=default_model,
        help=f"{MATCHERS} (default: the checkpoint's variant with --weights, else the model whose trained weights "
        "ship with las2)",
    )
    parser.add_argument(
        "--weights",
        default="default",
        help="checkpoint (.safetensors or .pth, e.g. the official LAS2_M.pth; the variant is read from it), "
        "'hf:<owner>/<repo>/<file>', 'hf:official/las2-m', 'default' (shipped weights) or 'random'",
    )
    parser.add_argument("--device", default="auto", help="cpu, cuda, cuda:N, mps or auto (default: auto)")
    parser.add_argument(
        "--iters", type=int, default=None, help=f"LAS2-H refinement iterations, 1..{MAX_ITERS} (default 4)"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help=f"CPU threads for torch, at least 1 (default: torch's choice). More than the CPU cores this process "
        f"can use ({usable_cores()} here) makes inference slower, not faster: the extra threads wait for busy "
        "cores (a warning says so)",
    )
    parser.add_argument(
        "--optimize",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="use the inference-only fast path (BatchNorm folded, channels-last; same outputs within 1e-4 px; "
        "default: on for the CPU); --no-optimize runs the plain model",
    )
    parser.add_argument(
        "--precision",
        choices=("fp32", "bf16", "fp16"),
        default="fp32",
        help="bf16: with --optimize, bfloat16 weights on oneDNN/AMX kernels (~2x faster on CPUs with AMX, "
        "disparity within 0.01 px EPE of fp32); without it, bf16 autocast. Falls back to fp32 with a warning "
        "where the CPU has no native bf16 (default: fp32)",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="torch.compile the model: faster for many pairs of one size (LAS2-S bf16 on a 2-core CPU ~10%% "
        "faster than --precision bf16 alone), but the first pair at each size compiles (~1.5 min on 2 cores, "
        "seconds from the compiler's cache). Needs a C++ compiler; without one it warns and runs uncompiled",
    )


def weights_argument(text: str | None) -> str | None:
    """The --weights option as the API takes it ('random'/'none' → None; :func:`las2.models.select.weights_spec`)."""
    from las2.weights_spec import weights_spec

    return weights_spec(text)


def build_matcher(args: argparse.Namespace, **options: Any) -> Any:
    """:func:`las2.inference.matchers.build_matcher` from the common options (``options``: e.g. ``max_disp``,
    ``sgbm_range`` for ``las2 eval``).

    Without --model the variant comes from the --weights checkpoint (or is the shipped model).
    """
    from las2.inference.matchers import build_matcher as build

    check_model_options(args)
    return build(
        args.model,
        weights=args.weights,
        device=args.device,
        threads=args.threads,
        iters=getattr(args, "iters", None),
        optimize=getattr(args, "optimize", None),
        precision=getattr(args, "precision", "fp32"),
        compile=getattr(args, "compile", False),
        onnx=getattr(args, "onnx", None) or None,
        runtime=getattr(args, "runtime", "torch"),
        **options,
    )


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
