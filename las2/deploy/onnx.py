"""ONNX export of LAS2 models and inference through onnxruntime.

The exported graph takes ``left``, ``right``: float32 B×3×H×W RGB in 0..255 (H, W multiples of 32) and returns
``disparity`` (float32 B×1×H×W, px, left view) and ``confidence`` (float32 B×1×H×W in [0, 1]), i.e. exactly
``model.infer(left, right)``. LAS2-H is exported at a fixed iteration count. Export uses the stock
``torch.onnx.export``: its TorchScript exporter up to opset 20 (faster graphs in onnxruntime), the
torch.export-based one (``dynamo=True``, needs ``onnxscript``) above or on request; nothing is patched.

- Fixed size (default): batch 1 and the given H×W are baked in (the fastest graph for TensorRT).
- ``dynamic=True``: batch, height and width are symbolic; height ∈ [64, 4096] and width ∈ [192, 8192], both
  multiples of 32 (width ≥ 192 because the cost volume has 48 hypotheses at 1/4 resolution).
- ``fp16=True``: weights and activations in float16; inputs and outputs stay float32 (Casts at both ends).

:func:`check_onnx` runs the graph with onnxruntime on a pair and compares it with the PyTorch model;
:func:`open_graph` loads a graph into onnxruntime. :class:`las2.inference.onnx.OnnxMatcher` is the matcher over
such a graph.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError, Las2Error

DEFAULT_OPSET = 18
MIN_OPSET = 16  # GridSample (LAS2-H exported with its own operations) needs 16
DYNAMO_MIN_OPSET = 18  # the torch.export-based exporter's native opset
TORCHSCRIPT_MAX_OPSET = 20  # the newest opset torch's TorchScript exporter writes
MAX_OPSET = 23  # the newest opset torch 2.13's dynamo exporter writes (newer ones fail inside onnxscript)
FIXED_HEIGHT = (32, 4096)  # bounds of a fixed-size export
FIXED_WIDTH = (32, 8192)
FP32_TOLERANCE = 1e-3  # px, max abs difference onnxruntime vs PyTorch in fp32
FP16_TOLERANCE = 1.0  # px, max abs difference of the fp16 graph vs the fp32 PyTorch model (see docs)
DYNAMIC_HEIGHT = (64, 4096)
DYNAMIC_WIDTH = (192, 8192)
INPUT_NAMES = ("left", "right")
OUTPUT_NAMES = ("disparity", "confidence")


def _require_onnx(exporter: str) -> None:
    modules = ("onnx", "onnxruntime") + (("onnxscript",) if exporter == "dynamo" else ())
    for module in modules:
        try:
            __import__(module)
        except ImportError as exc:
            raise Las2Error(f"ONNX export needs the '{module}' package: pip install 'las2[onnx]'") from exc


def _check_size(height: int, width: int, dynamic: bool) -> None:
    if height <= 0 or width <= 0 or height % 32 or width % 32:
        raise InputError(f"export size must be positive multiples of 32, got {height}×{width}")
    if not (FIXED_HEIGHT[0] <= height <= FIXED_HEIGHT[1] and FIXED_WIDTH[0] <= width <= FIXED_WIDTH[1]):
        raise InputError(
            f"export size must be within height {FIXED_HEIGHT[0]}..{FIXED_HEIGHT[1]} and width "
            f"{FIXED_WIDTH[0]}..{FIXED_WIDTH[1]} px, got {height}×{width}"
        )
    if dynamic and not (
        DYNAMIC_HEIGHT[0] <= height <= DYNAMIC_HEIGHT[1] and DYNAMIC_WIDTH[0] <= width <= DYNAMIC_WIDTH[1]
    ):
        raise InputError(
            f"a dynamic export is traced at a size inside its range: height {DYNAMIC_HEIGHT}, "
            f"width {DYNAMIC_WIDTH} (got {height}×{width})"
        )


def _is_iterative(model: Any) -> bool:
    from las2.models.records import is_iterative

    return bool(is_iterative(model))


def _is_feed_forward(model: Any) -> bool:
    from las2.models.records import is_iterative

    return is_iterative(model, default=None) is False


def _graph_module(model: Any, iters: int | None, fp16: bool, fold_bn: bool = True, graph_ops: bool = True) -> Any:
    """The module traced for export: ``forward(left, right) → (disparity, confidence)`` of ``model.infer``."""
    import copy

    import torch
    from torch import nn

    class InferGraph(nn.Module):
        """(left, right) float32 B×3×H×W 0..255 → (disparity, confidence) float32 B×1×H×W."""

        def __init__(self, net: nn.Module, iters: int | None, fp16: bool) -> None:
            super().__init__()
            self.net = net
            self.iters = iters
            self.fp16 = fp16

        def forward(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            if self.fp16:
                left, right = left.half(), right.half()
            kwargs = {"iters": self.iters} if self.iters is not None else {}
            disparity, confidence = self.net.infer(left, right, **kwargs)
            return disparity.float(), confidence.float()

    if graph_ops and callable(getattr(model, "use_inference_components", None)):
        # a copy of the one model with BN folded and its export components swapped in (S/M/L: MatMul + Gather
        # volume, explicit softmaxes, loop-free upsampling; H: gathers instead of GridSample, merged GRU gates,
        # loop-invariant context conv hoisted); its own forward is traced.
        from las2.deploy.inference import EXPORT_OPTIONS, optimize_for_inference

        net = optimize_for_inference(model, EXPORT_OPTIONS, fold_bn=fold_bn).model
    else:
        net = copy.deepcopy(model).eval()
        if fold_bn:
            from las2.deploy.fuse import fold_batchnorm

            fold_batchnorm(net)
    if fp16:
        net = net.half()
    if iters is not None and not _is_iterative(model):
        raise InputError("--iters applies to LAS2-H only (S/M/L are feed-forward)")
    return InferGraph(net, iters, fp16).eval()


def export_onnx(
    model: Any,
    path: str | Path,
    height: int = 384,
    width: int = 1248,
    dynamic: bool = False,
    opset: int = DEFAULT_OPSET,
    fp16: bool = False,
    iters: int | None = None,
    exporter: str = "auto",
    fold_bn: bool = True,
    graph_ops: bool = True,
    verbose: bool = False,
) -> Path:
    """Export ``model.infer`` to an ONNX file (single file, weights embedded).

    Args:
        model: a LAS2 model (S/M/L/H) in eval mode, on the CPU. It is not modified (a copy is exported).
        path: output ``.onnx`` file; its folder is created.
        height, width: input size (multiples of 32). For ``dynamic`` exports, the size the graph is traced at.
        dynamic: symbolic batch, height and width (ranges in the module docstring).
        opset: ONNX opset, 16 or more (17 suits TensorRT 8.5/8.6 on JetPack 5/6.0; 18 is the default).
        fp16: float16 weights and activations (float32 inputs/outputs).
        iters: GRU iterations baked into a LAS2-H graph (default: the model's own, 4).
        exporter: ``"dynamo"`` (``torch.onnx.export(dynamo=True)``, torch's default, opset ≥ 18),
            ``"torchscript"`` (``dynamo=False``, opset 16–20) or ``"auto"``: torchscript up to opset 20 (its
            graphs run 1.17× (S) and 1.18× (H) faster in onnxruntime: GELU stays one fusable pattern; and
            torch's down-conversion from 18 cannot convert Pad), dynamo above 20 and for ``fp16`` exports of
            the model's own operations.
        fold_bn: fold BatchNorm into the convolutions before export (same function, a leaner graph).
        graph_ops: export the model with its export components: S/M/L with those of
            :data:`las2.deploy.inference.EXPORT_OPTIONS` (the cost volume is one MatMul + Gather and the softmaxes
            are explicit, faster in onnxruntime than the reference 48-step loop and channel-axis Softmax);
            H with :meth:`las2.models.las2_h.LAS2H.use_inference_components` (gathers instead of GridSample,
            merged GRU gates; faster in onnxruntime). False exports
            the model's own operations.
        verbose: show the exporter's progress messages and warnings.
    Returns:
        The written path. The file's opset is checked to be the requested one.
    """
    if not MIN_OPSET <= opset <= MAX_OPSET:
        raise InputError(
            f"opset must be between {MIN_OPSET} (GridSample) and {MAX_OPSET} (the newest torch writes), got {opset}"
        )
    if exporter == "auto":
        needs_dynamo = opset > TORCHSCRIPT_MAX_OPSET or (fp16 and not graph_ops and opset >= DYNAMO_MIN_OPSET)
        exporter = "dynamo" if needs_dynamo else "torchscript"
    if exporter not in ("dynamo", "torchscript"):
        raise InputError(f"exporter must be 'auto', 'dynamo' or 'torchscript', got {exporter!r}")
    if fp16 and not _is_feed_forward(model):
        # LAS2-H's lookup returns float32 (``.float()``) into float16 convolutions: a .half() copy cannot run.
        raise InputError(
            "--fp16 export is for LAS2-S/M/L; for LAS2-H export fp32 and let the runtime pick fp16 "
            "(e.g. trtexec --fp16)"
        )
    if fp16 and exporter == "torchscript" and not graph_ops:
        # The TorchScript exporter turns the model's float16 torch.arange (regression) into an fp16 ONNX
        # Range, which ONNX does not allow; the dynamo exporter emits an integer Range and a Cast.
        raise InputError(f"--fp16 with the model's own ops needs the dynamo exporter (opset >= {DYNAMO_MIN_OPSET})")
    _require_onnx(exporter)
    import onnx

    if exporter == "torchscript" and opset > TORCHSCRIPT_MAX_OPSET:
        raise InputError(
            f"the TorchScript exporter writes opset {TORCHSCRIPT_MAX_OPSET} at most; use exporter='dynamo'"
        )
    if exporter == "dynamo" and opset < DYNAMO_MIN_OPSET:
        raise InputError(f"the dynamo exporter writes opset {DYNAMO_MIN_OPSET} or newer; use exporter='torchscript'")
    _check_size(height, width, dynamic)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    graph = _graph_module(model, iters, fp16, fold_bn, graph_ops)
    with _quiet(verbose):
        try:
            if exporter == "dynamo":
                _export_dynamo(graph, path, height, width, dynamic, opset, verbose)
            else:
                _export_torchscript(graph, path, height, width, dynamic, opset, verbose)
        except Las2Error:
            raise
        except Exception as exc:  # the exporters raise many types; report them as one clear error
            raise Las2Error(f"ONNX export failed ({exporter} exporter): {type(exc).__name__}: {exc}") from exc
    try:
        onnx.checker.check_model(str(path), full_check=True)
    except Exception as exc:
        raise Las2Error(f"the exported graph {path} is not valid ONNX: {exc}") from exc
    written = {o.domain: o.version for o in onnx.load(str(path), load_external_data=False).opset_import}
    if written.get("", written.get("ai.onnx")) != opset:
        raise Las2Error(
            f"the exporter wrote opset {written.get('')} instead of {opset} to {path}; try another --opset or exporter"
        )
    return path


@contextlib.contextmanager
def _quiet(verbose: bool) -> Any:
    """Silence the exporters' progress prints, warnings and log lines unless ``verbose``."""
    if verbose:
        yield
        return
    import logging

    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _examples(height: int, width: int, batch: int) -> tuple[Any, Any]:
    import torch

    return torch.full((batch, 3, height, width), 128.0), torch.full((batch, 3, height, width), 127.0)


def _export_dynamo(graph: Any, path: Path, height: int, width: int, dynamic: bool, opset: int, verbose: bool) -> None:
    import torch
    from torch.export import Dim

    dynamic_shapes = None
    if dynamic:
        b = Dim("batch", min=1, max=64)
        h = 32 * Dim("height_32", min=DYNAMIC_HEIGHT[0] // 32, max=DYNAMIC_HEIGHT[1] // 32)
        w = 32 * Dim("width_32", min=DYNAMIC_WIDTH[0] // 32, max=DYNAMIC_WIDTH[1] // 32)
        dynamic_shapes = ({0: b, 2: h, 3: w}, {0: b, 2: h, 3: w})
    # A traced batch of 1 would be specialised to 1, so dynamic graphs are traced at batch 2.
    program = torch.onnx.export(
        graph,
        _examples(height, width, 2 if dynamic else 1),
        dynamo=True,
        opset_version=opset,
        input_names=list(INPUT_NAMES),
        output_names=list(OUTPUT_NAMES),
        dynamic_shapes=dynamic_shapes,
        external_data=False,
        verbose=verbose,
    )
    program.save(str(path), external_data=False)


def _export_torchscript(
    graph: Any, path: Path, height: int, width: int, dynamic: bool, opset: int, verbose: bool
) -> None:
    import torch

    axes = {0: "batch", 2: "height", 3: "width"}
    torch.onnx.export(
        graph,
        _examples(height, width, 1),
        str(path),
        dynamo=False,
        opset_version=opset,
        input_names=list(INPUT_NAMES),
        output_names=list(OUTPUT_NAMES),
        dynamic_axes={name: axes for name in INPUT_NAMES + OUTPUT_NAMES} if dynamic else None,
        do_constant_folding=True,
        verbose=verbose,
    )


@dataclass
class OnnxCheck:
    """onnxruntime vs PyTorch on one pair: max / mean abs differences (px for disparity)."""

    disparity_max_abs: float
    disparity_mean_abs: float
    confidence_max_abs: float
    height: int
    width: int

    def passed(self, tolerance: float) -> bool:
        return bool(np.isfinite(self.disparity_max_abs)) and self.disparity_max_abs <= tolerance


@dataclass
class OnnxGraph:
    """An onnxruntime session over a LAS2 graph: ``run`` takes float32 B×3×H×W (0..255) left/right and returns
    (disparity, confidence) float32 B×1×H×W; ``fixed_size`` (H, W) and ``fixed_batch`` are None when dynamic."""

    session: Any
    path: Path
    fixed_size: tuple[int, int] | None
    fixed_batch: int | None

    def run(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw graph call: float32 B×3×H×W inputs (0..255) → (disparity, confidence) float32 B×1×H×W."""
        feeds = {
            "left": np.ascontiguousarray(left, dtype=np.float32),
            "right": np.ascontiguousarray(right, dtype=np.float32),
        }
        disparity, confidence = self.session.run(list(OUTPUT_NAMES), feeds)
        return disparity, confidence


def open_graph(path: str | Path, threads: int | None = None, providers: list[str] | None = None) -> OnnxGraph:
    """Load a graph written by :func:`export_onnx` into onnxruntime (``threads``: intra-op threads, None for
    onnxruntime's default; ``providers``: default CPU)."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise Las2Error("onnxruntime is not installed: pip install 'las2[onnx]'") from exc
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no such ONNX file: {path}")
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads:
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(str(path), sess_options=options, providers=providers or ["CPUExecutionProvider"])
    except Exception as exc:
        raise InputError(f"cannot load ONNX graph {path}: {exc}") from exc
    names = [i.name for i in session.get_inputs()]
    if names[:2] != list(INPUT_NAMES):
        raise InputError(f"{path} is not a LAS2 graph (inputs {names}, expected {list(INPUT_NAMES)})")
    shape = session.get_inputs()[0].shape
    fixed_size = (int(shape[2]), int(shape[3])) if isinstance(shape[2], int) and isinstance(shape[3], int) else None
    fixed_batch = int(shape[0]) if isinstance(shape[0], int) else None
    return OnnxGraph(session, path, fixed_size, fixed_batch)


def compare_onnx(
    path: str | Path, model: Any, left: Any, right: Any, iters: int | None = None, threads: int | None = None
) -> OnnxCheck:
    """Run the graph with onnxruntime and ``model.infer`` in fp32 PyTorch on the same pair; compare outputs.

    Args:
        path: exported ``.onnx`` file.
        model: the PyTorch model it was exported from.
        left, right: float32 arrays or tensors B×3×H×W in 0..255 of a size the graph accepts.
        iters: LAS2-H iterations (must match the export).
    """
    import torch

    left_np = np.ascontiguousarray(np.asarray(left, dtype=np.float32))
    right_np = np.ascontiguousarray(np.asarray(right, dtype=np.float32))
    disparity, confidence = open_graph(path, threads=threads).run(left_np, right_np)
    kwargs = {"iters": iters} if iters is not None else {}
    with torch.inference_mode():
        ref_d, ref_c = model.infer(torch.from_numpy(left_np), torch.from_numpy(right_np), **kwargs)
    diff = np.abs(disparity - ref_d.float().numpy())
    return OnnxCheck(
        disparity_max_abs=float(diff.max()),
        disparity_mean_abs=float(diff.mean()),
        confidence_max_abs=float(np.abs(confidence - ref_c.float().numpy()).max()),
        height=int(left_np.shape[2]),
        width=int(left_np.shape[3]),
    )


def check_onnx(path: str | Path, model: Any, left: Any, right: Any, iters: int | None = None) -> float:
    """Max abs disparity difference (px), onnxruntime vs PyTorch, on one pair (see :func:`compare_onnx`)."""
    return compare_onnx(path, model, left, right, iters=iters).disparity_max_abs
