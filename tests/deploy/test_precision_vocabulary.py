"""One precision vocabulary: precision= fp32|bf16|fp16, amp= / --amp deprecated."""

from __future__ import annotations

import warnings

import pytest

from las2.deploy.precision import PRECISIONS, precision_from_amp
from las2.errors import InputError


def test_precision_names_and_the_deprecated_amp_spelling():
    assert PRECISIONS == ("fp32", "bf16", "fp16")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert precision_from_amp(None, "bf16") == "bf16"
        assert precision_from_amp("none", None) == "fp32"
    with pytest.warns(FutureWarning, match="amp= is deprecated.*precision=fp16"):
        assert precision_from_amp("fp16", "fp32") == "fp16"
    with pytest.warns(FutureWarning), pytest.raises(InputError, match="contradict"):
        precision_from_amp("fp16", "bf16")
    with pytest.raises(InputError, match="precision must be one of"):
        precision_from_amp(None, "int4")


def test_stereo_matcher_amp_warns_and_fp16_is_for_cuda():
    from las2 import StereoMatcher

    with pytest.warns(FutureWarning, match="amp= is deprecated"):
        matcher = StereoMatcher("las2-s", weights=None, amp="bf16", optimize=False)
    assert matcher.precision in ("bf16", "fp32")  # fp32 where this CPU has no native bf16 (with its warning)
    with pytest.raises(InputError, match="fp16 is for CUDA"):
        StereoMatcher("las2-s", weights=None, precision="fp16")
