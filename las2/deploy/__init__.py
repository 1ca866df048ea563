"""Deployment: ONNX export and onnxruntime inference, a faster CPU inference copy, run-time settings.

Modules (import them directly; nothing here is imported by ``import las2``):

- :mod:`las2.deploy.onnx`: :func:`~las2.deploy.onnx.export_onnx`, :func:`~las2.deploy.onnx.check_onnx`,
  :func:`~las2.deploy.onnx.open_graph` (the session behind :class:`las2.inference.onnx.OnnxMatcher`).
- :mod:`las2.deploy.inference`: :func:`~las2.deploy.inference.optimize_for_inference`, an inference-only copy
  of a trained model (BatchNorm folded, GEMM FasterNet blocks, channels-last; for S/M/L the model's faster cost
  volume and upsampling components), which runs the model's own forward.
- :mod:`las2.deploy.fuse`: BatchNorm folding. :mod:`las2.deploy.blocks`: the inference building blocks.
  :mod:`las2.deploy.h_fast`: LAS2-H's oneDNN-specific inference pieces (fused conv + activation, merged gates).
- :mod:`las2.deploy.runtime`: threads, bf16/fp16 autocast, ``torch.compile``, strict fp32 on CUDA.

See ``docs/deployment.md``.
"""
