"""One factory for every matcher: the LAS2 models, the classical SGBM baseline and exported ONNX graphs.

>>> matcher = las2.inference.matchers.build_matcher("las2-m", weights="LAS2_M.pth", device="cpu", threads=2)
>>> matcher.predict(left, right).disparity          # float32 H×W, px

Every command and module that needs a matcher asks :func:`build_matcher`; whether a name means a classical
matcher (no weights, no network, any input size) is decided in one place, :func:`las2.inference.classical.is_classical`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from las2.errors import InputError
from las2.inference.classical import build_classical, check_no_weights, is_classical


def is_onnx(name: Any) -> bool:
    """Whether ``name`` is the path of an exported ONNX graph (``*.onnx``)."""
    return isinstance(name, str | Path) and str(name).lower().endswith(".onnx")


def build_matcher(
    name: Any = None,
    weights: str | Path | None = "default",
    device: str | None = "cpu",
    threads: int | None = None,
    *,
    iters: int | None = None,
    optimize: bool | None = None,
    precision: str = "fp32",
    compile: bool = False,
    max_disp: float | None = None,
    sgbm_range: str = "fixed",
    onnx: str | Path | None = None,
    runtime: str = "torch",
    heap: str = "bounded",
) -> Any:
    """A matcher with ``predict(left, right) -> StereoPrediction``, for any name las2 knows.

    Args:
        name: a LAS2 model (``las2-s`` … ``las2-h``; None: the ``weights`` checkpoint's variant or the shipped
            model), ``sgbm``, the path of an ``.onnx`` graph, or a built ``torch.nn.Module``.
        weights: ``"default"``, ``"random"``/``"none"``/None, a checkpoint path or an ``hf:`` spec (see
            :class:`las2.StereoMatcher`); classical matchers and ONNX graphs take none.
        device, threads, iters, optimize, precision, compile: as for :class:`las2.StereoMatcher` (ONNX graphs
            take only ``threads``; ``precision`` must stay ``fp32`` and ``compile`` off for them and for SGBM).
        max_disp: the classical matcher's search range (px); the networks' range is fixed (192 px).
        sgbm_range: ``"fixed"`` (0..max_disp) or ``"gt"`` (each image's ground-truth range: an evaluation
            oracle returned as is, see :func:`build_classical`).
        onnx: an ONNX graph to run instead of ``name`` (``las2 eval/predict --onnx``).
        runtime: ``"torch"``, or ``"auto"`` (``las2 predict``'s default): the shipped model's cached ONNX graph
            through onnxruntime where the options allow it (:func:`las2.inference.graph_cache.quick_start_graph`),
            else PyTorch.
        heap: ``"bounded"`` or ``"system"``: glibc's allocator policy of a LAS2 network on the CPU (see
            :class:`las2.StereoMatcher`); SGBM and ONNX graphs leave the allocator alone.
    Returns:
        :class:`las2.StereoMatcher` (LAS2 models), :class:`las2.inference.sgbm.SGBMMatcher`,
        :class:`las2.inference.onnx.OnnxMatcher`, or for
        ``sgbm_range="gt"`` :class:`las2.inference.classical.GroundTruthRangeSGBM`.
    """
    from las2.deploy.runtime import check_heap_policy
    from las2.weights_spec import weights_spec

    check_heap_policy(heap)
    weights = weights_spec(weights)
    if onnx is None and is_onnx(name):
        name, onnx = None, name
    if sgbm_range != "fixed" and not is_classical(name if onnx is None else None):
        raise InputError(f"sgbm_range {sgbm_range!r} (--sgbm-range {sgbm_range}) applies to --model sgbm only")
    if onnx is not None:
        from las2.inference.onnx import OnnxMatcher

        if precision != "fp32":
            raise InputError("--precision applies to PyTorch models; an ONNX graph runs in its own precision")
        if compile:
            raise InputError("--compile applies to PyTorch models; onnxruntime optimises the ONNX graph itself")
        if name is not None or weights not in ("default", None):
            raise InputError("--onnx runs the graph's own weights; drop --model / --weights")
        return OnnxMatcher(onnx, threads=threads)
    if runtime not in ("torch", "auto"):
        raise InputError(f"runtime must be 'torch' or 'auto', got {runtime!r}")
    if runtime == "auto" and not is_classical(name):
        graph = _quick_start(name, weights, device, iters, optimize, precision, compile, threads)
        if graph is not None:
            return graph
    from las2.inference.api import StereoMatcher

    if is_classical(name):
        if compile:
            raise InputError(f"--compile applies to the LAS2 networks, not to {name}")
        check_no_weights(name, weights)
        matcher = build_classical(name, threads=threads, max_disp=max_disp, sgbm_range=sgbm_range)
        return matcher

    return StereoMatcher(
        name,
        weights=weights,
        device=device,
        iters=iters,
        threads=threads,
        optimize=optimize,
        precision=precision,
        compile=compile,
        heap=heap,
    )


def _quick_start(name, weights, device, iters, optimize, precision, compile, threads) -> Any:
    """An :class:`~las2.inference.onnx.OnnxMatcher` on the shipped model's cached graph, or None."""
    from las2.inference.graph_cache import quick_start_graph

    graph = quick_start_graph(
        name, weights, device, optimize=optimize, precision=precision, compile=compile, iters=iters
    )
    if graph is None:
        return None
    from las2.inference.onnx import OnnxMatcher

    matcher = OnnxMatcher(graph, threads=threads)
    matcher.model_name = graph.stem.rsplit("-", 1)[0]
    matcher.weights_description = f"shipped default weights, as the onnxruntime graph cached in {graph}"
    return matcher
