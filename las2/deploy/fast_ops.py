"""Former home of the fast and export forms of the S/M/L functional steps; they are model maths and now live
beside their references, as components of the one LAS2 forward:

- correlation variants (``correlation_band``, ``correlation_inplace``, ``correlation_gather``):
  :mod:`las2.models.cost_volume` (component :class:`~las2.models.cost_volume.Correlation`);
- regression and upsampling variants (``softmax_context_upsample``, ``graph_context_upsample``,
  ``graph_disparity_regression``, ``softmax_channels``): :mod:`las2.models.upsampling` (components
  :class:`~las2.models.upsampling.SoftArgmax`, :class:`~las2.models.upsampling.ContextUpsampler`);
- ``normalize_image``: :mod:`las2.models.las2` (component :class:`~las2.models.las2.ImageNormalizer`).

The names are re-exported here for the LAS2-H inference modules (:mod:`las2.deploy.h_fast`,
:mod:`las2.deploy.h_graph`) and existing imports.
"""

from __future__ import annotations

from las2.models.cost_volume import correlation_band, correlation_gather, correlation_inplace
from las2.models.las2 import normalize_image
from las2.models.upsampling import (
    graph_context_upsample,
    graph_disparity_regression,
    softmax_channels,
    softmax_context_upsample,
)

__all__ = [
    "correlation_band",
    "correlation_gather",
    "correlation_inplace",
    "graph_context_upsample",
    "graph_disparity_regression",
    "normalize_image",
    "softmax_channels",
    "softmax_context_upsample",
]
