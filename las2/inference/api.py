"""High-level Python API: ``las2.StereoMatcher``.

>>> matcher = las2.StereoMatcher("las2-s", weights="LAS2_S.pth")
>>> result = matcher.predict("left.png", "right.png")
>>> result.disparity.shape, result.confidence.max() <= 1
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np

from las2.devices import resolve_device
from las2.errors import InputError
from las2.inference.classical import is_classical, is_classical_matcher
from las2.inference.padding import InputPadder
from las2.inference.prediction import StereoPrediction
from las2.inference.protocol import PairPipeline


class StereoMatcher(PairPipeline):
    """Disparity from rectified stereo pairs with a LAS2 model.

    Args:
        model: ``las2-s``, ``las2-m``, ``las2-l``, ``las2-h``, an already built ``torch.nn.Module`` following the
            LAS2 interface, or None (default): the variant of the ``weights`` checkpoint, or without a checkpoint
            the model whose trained weights ship with las2. (``sgbm`` still works and warns that it is
            deprecated: the OpenCV baseline is :class:`las2.inference.sgbm.SGBMMatcher`, also built by
            :func:`las2.inference.build_matcher`.)
            A name that contradicts the checkpoint is a :class:`~las2.errors.CheckpointError`.
        weights: ``"default"`` (the weights shipped with las2 for this model, or random initialisation with a
            warning when none ship), ``None`` (random initialisation, no warning), a checkpoint path
            (``.safetensors``/``.pth``) or ``"hf:<owner>/<repo>/<file>"`` / ``"hf:official/<variant>"``.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"`` or ``"auto"``.
        iters: refinement iterations for LAS2-H (default 4); must be ≥ 1. Ignored by feed-forward models.
        amp: deprecated spelling of ``precision`` (``"bf16"``, ``"fp16"``); warns, and goes in the next release.
        threads: CPU threads for torch (``torch.set_num_threads``, at least 1), or None to leave as is.
        optimize: run an inference-only copy of the model (BatchNorm folded, channels-last, GEMM blocks; see
            :func:`las2.deploy.inference.optimize_for_inference`): faster on the CPU, outputs within
            1e-4 px of the reference model. None (default): on for a model built from a name on the CPU (where
            it is measured); off on CUDA/MPS and for a module you pass (it is used as given; ``optimize=True``
            transforms it in place). ``False`` runs the plain model, e.g. for bit-exact comparisons with
            :func:`las2.create_model`.
        precision: ``"fp32"`` (default), ``"bf16"`` or ``"fp16"``. bf16: with ``optimize`` the copy's weights are
            cast to bfloat16 and it runs on oneDNN's bf16 (AMX) kernels, else the original model runs under bf16
            autocast; the disparity stays float32 (see :mod:`las2.deploy.precision` for the measured accuracy).
            Falls back to fp32 with a :class:`las2.deploy.precision.PrecisionFallbackWarning` on CPUs without
            native bf16. fp16: float16 autocast, for CUDA.
        compile: run the model through ``torch.compile`` (inductor; :func:`las2.deploy.runtime.compile_model`).
            With ``optimize`` the compiled copy is built with :data:`las2.deploy.inference.COMPILE_OPTIONS` (no
            GEMM blocks, which the compiler fuses worse). For many pairs of one size: the first call at each
            padded input size compiles (minutes on a small CPU, seconds once inductor's disk cache holds it), and
            after 8 sizes torch runs new sizes uncompiled. Needs a C++ compiler on the CPU (Triton on CUDA);
            where compiling fails, the model runs uncompiled after one
            :class:`las2.deploy.runtime.CompileFallbackWarning`. Not for the classical matcher.
        heap: what a LAS2 network on the CPU does with glibc's allocator. ``"bounded"`` (default): the process's
            thresholds are fixed (:func:`las2.deploy.runtime.bound_heap_for_model`: blocks from 32 MB up mapped
            on their own, the heap's free top returned above 128 MB, 512 MB for LAS2-H) and the first call at
            each input size runs inside :func:`las2.deploy.runtime.compact_heap`, so resident memory stays flat
            over many calls without page faults on each, as in ``las2 predict`` on a folder. Process-wide; it
            changes nothing where the environment sets ``MALLOC_*`` or a ``malloc`` entry of ``GLIBC_TUNABLES``
            (yours win), nor off glibc. ``"system"``: glibc's own adaptive thresholds (a single call may be a
            little faster, at a higher peak). Ignored on CUDA/MPS and by the classical matcher.

    Thread safety: :meth:`predict` may be called from several threads on one matcher; image conversion and
    padding run concurrently, the model calls are serialised by a lock (the fast LAS2-H pass keeps per-pass
    buffers). For parallel inference, give each thread its own matcher.
    """

    def __init__(
        self,
        model: Any = None,
        weights: str | Path | None = "default",
        device: str | None = "cpu",
        iters: int | None = None,
        amp: str | None = None,
        threads: int | None = None,
        optimize: bool | None = None,
        precision: str = "fp32",
        compile: bool = False,
        heap: str = "bounded",
    ) -> None:
        import torch

        from las2.deploy.precision import precision_from_amp
        from las2.deploy.runtime import bound_heap_for_model, check_heap_policy, set_threads
        from las2.models.records import is_iterative

        if threads is not None:
            set_threads(threads)
        if iters is not None and int(iters) < 1:
            raise InputError(f"iters must be at least 1, got {iters}")
        self.heap = check_heap_policy(heap)
        self.device = resolve_device(device)
        self.precision = precision_from_amp(amp, precision)
        self.iters = iters
        self.amp: str | None = "fp16" if self.precision == "fp16" else None  # autocast dtype name, or None
        self.backend: Any = None
        self.model: Any = None
        self._compiled: Any = None  # the compiled runner of self.model (compile=True)
        self._lock = threading.Lock()  # one model call at a time (see the class docstring)
        self._shapes_run: set[tuple[int, ...]] = set()  # padded input shapes the model has run at
        if isinstance(model, torch.nn.Module):
            self.model_name = type(model).__name__
            self.model = model
            self.weights_description = "weights of the given module"
        elif is_classical(model) or is_classical_matcher(model):  # deprecated: SGBM is a matcher of its own
            import warnings

            from las2.inference.classical import build_classical, check_no_weights

            warnings.warn(
                "StereoMatcher('sgbm') is deprecated and goes in the next release; use "
                "las2.inference.build_matcher('sgbm') or las2.inference.sgbm.SGBMMatcher",
                FutureWarning,
                stacklevel=2,
            )
            name = str(model).strip().lower() if isinstance(model, str) else "sgbm"
            check_no_weights(name, weights)
            self.backend = build_classical(name, threads=threads) if isinstance(model, str) else model
            self.model_name = getattr(self.backend, "model_name", name)
            self.weights_description = f"none (classical OpenCV StereoSGBM: {self.backend!r})"
        else:
            from las2.models.registry import create_model
            from las2.models.select import choose_model

            choice = choose_model(None if model is None else str(model), weights)
            self.model_name, self.weights_description = choice.name, choice.description
            self.model = create_model(choice.name, weights=choice.weights)
            optimize = self.device == "cpu" if optimize is None else optimize
        self.parameter_count = 0 if self.model is None else sum(p.numel() for p in self.model.parameters())
        """Parameters of the network as built (before an optimised copy folds its BatchNorms); 0 for SGBM."""
        if self.model is not None:
            self.model = self.model.to(self.device).eval()
            self._apply_precision(optimize, compile)
            if compile:
                from las2.deploy.runtime import compile_model

                self._compiled = compile_model(self.model, dynamic=False)
        else:
            if compile:
                raise InputError(f"compile applies to LAS2 networks, not to the classical matcher {self.model_name!r}")
            self.precision = "fp32"
        self.optimized = bool(optimize) and self.model is not None
        on_cpu = self.model is not None and self.device == "cpu"
        self.heap_bounded = self.heap == "bounded" and on_cpu and bound_heap_for_model(self.model)
        """Whether this matcher bounded the process's heap (``heap="bounded"`` on the CPU, where glibc allows it)."""
        self._model_takes_iters = self.iters is not None and self.model is not None and is_iterative(self.model)
        self._takes_uint8 = _takes_uint8(self.model)

    @property
    def max_disparity(self) -> float:
        """The largest disparity (px) the matcher searches at its input resolution (192 for LAS2 models)."""
        if self.backend is not None:
            return float(getattr(self.backend, "max_disp", 192))
        config = getattr(self.model, "config", None)
        return float(getattr(config, "max_disp", 192))

    def _apply_precision(self, optimize: bool | None, compile: bool = False) -> None:
        """Optimised copy (the compiler's options with ``compile``) and/or bf16 (weights cast with
        ``optimize``, autocast without); see ``precision``."""
        from las2.deploy.precision import resolve_precision

        self.precision = resolve_precision(self.precision, self.device)
        if self.precision == "fp16":
            if self.device == "cpu":
                raise InputError("precision fp16 is for CUDA (float16 autocast); on the CPU use bf16 or fp32")
            return  # float16 autocast around the model (self.amp)
        if optimize:
            from las2.deploy.inference import optimize_for_inference

            self.model = optimize_for_inference(self.model, inplace=True, for_compile=compile, precision=self.precision)
        elif self.precision == "bf16":
            self.amp = "bf16"

    @property
    def runner(self) -> Any:
        """The module a forward runs: the compiled copy with ``compile``, else :attr:`model` (its optimised copy
        with ``optimize``); called as ``runner(left, right, test_mode=True)`` on B×3×H×W tensors in 0..255."""
        return self._compiled if self._compiled is not None else self.model

    def __repr__(self) -> str:
        return f"StereoMatcher(model={self.model_name!r}, device={self.device!r}, weights={self.weights_description!r})"

    def run_pairs(self, pairs: list[tuple[np.ndarray, np.ndarray]], confidence: bool) -> list[StereoPrediction]:
        """Pad, run the network (or the classical matcher this matcher wraps), crop back; see :meth:`predict`."""
        if self.backend is not None:
            with self._lock:
                return self.backend.run_pairs(pairs, confidence)
        return self._predict_tensors(pairs, confidence)

    def _predict_tensors(
        self, pairs: list[tuple[np.ndarray, np.ndarray]], confidence: bool = True
    ) -> list[StereoPrediction]:
        import torch

        from las2.deploy.runtime import autocast

        # uint8 views stay uint8 up to the network's normaliser (a quarter of the memory of float32 copies)
        as_float = not self._takes_uint8
        left, right = (_batch_tensor([p[i] for p in pairs], as_float) for i in (0, 1))
        padder = InputPadder(left.shape[2], left.shape[3])
        left, right = padder.pad(left.to(self.device), right.to(self.device))
        kwargs = {"iters": self.iters} if self._model_takes_iters else {}
        runner = self.runner
        with self._lock, torch.inference_mode(), autocast(self.device, self.amp), self._first_call_heap(left.shape):
            if confidence and hasattr(self.model, "infer"):
                disparity, confidence_map = runner.infer(left, right, **kwargs)
            else:
                disparity, confidence_map = runner(left, right, test_mode=True, **kwargs), None
        disparity = padder.unpad(disparity.float())[:, 0].cpu().numpy().astype(np.float32)
        if confidence_map is not None:
            confidence_map = padder.unpad(confidence_map.float())[:, 0].cpu().numpy().astype(np.float32)
        return [
            StereoPrediction(disparity[i], None if confidence_map is None else confidence_map[i])
            for i in range(len(pairs))
        ]

    def _first_call_heap(self, input_shape: tuple[int, ...]) -> Any:
        """:func:`las2.deploy.runtime.compact_heap` for the first CPU call at each (padded) input shape, the
        call that creates oneDNN's primitives and packed weights; a no-op with ``heap="system"`` and unless the
        process bounded its heap (:func:`las2.deploy.runtime.bound_heap`). Called under the lock."""
        import contextlib

        from las2.deploy.runtime import compact_heap

        if self.device != "cpu" or self.heap != "bounded" or tuple(input_shape) in self._shapes_run:
            return contextlib.nullcontext()
        self._shapes_run.add(tuple(input_shape))
        return compact_heap()


def _batch_tensor(images: list[np.ndarray], as_float: bool) -> Any:
    """H×W×3 RGB arrays of one size (uint8 or float32) → B×3×H×W tensor (float32 when ``as_float``; arrays of
    mixed dtypes stack as float32)."""
    import torch

    batch = torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2)  # uint8 or float32 (what to_rgb gives)
    return (batch.float() if as_float else batch).contiguous()


def _takes_uint8(model: Any) -> bool:
    """Whether ``model`` (or the network inside an inference or compiled wrapper) normalises its input images
    itself with :class:`las2.models.las2.ImageNormalizer`, and so takes uint8 images as they are."""
    from las2.models.las2 import ImageNormalizer
    from las2.models.records import wrapped_model

    while model is not None:  # CompiledModel → InferenceModel → network
        if isinstance(getattr(model, "normalize", None), ImageNormalizer):
            return True
        model = wrapped_model(model)
    return False
