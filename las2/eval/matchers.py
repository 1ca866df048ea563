"""The SGBM baseline given each image's ground-truth disparity range (an evaluation oracle).

Both live in :mod:`las2.inference.classical` (with the one answer to "is it SGBM?",
:func:`~las2.inference.classical.is_classical`, re-exported here as ``is_sgbm`` for existing callers); matchers
are built by :func:`las2.inference.matchers.build_matcher`.
"""

from las2.inference.classical import GroundTruthRangeSGBM  # noqa: F401
from las2.inference.classical import is_classical as is_sgbm  # noqa: F401
