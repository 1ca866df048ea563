"""One matcher factory (LAS2 models, SGBM, ONNX), one device resolver, one padding rule, one weights reading."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from las2.devices import resolve_device, resolve_torch_device
from las2.errors import InputError
from las2.inference.api import StereoMatcher
from las2.inference.classical import GroundTruthRangeSGBM, is_classical, size_multiple
from las2.inference.matchers import build_matcher
from las2.inference.padding import InputPadder
from las2.weights_spec import weights_spec


def test_build_matcher_serves_las2_models_with_the_api_options():
    matcher = build_matcher("las2-s", weights="random", device="cpu", threads=1, optimize=False)
    assert isinstance(matcher, StereoMatcher) and matcher.model_name == "las2-s" and not matcher.optimized
    assert matcher.weights_description.startswith("random")


def test_build_matcher_serves_sgbm():
    pytest.importorskip("cv2", reason="SGBM needs las2[sgbm]")
    matcher = build_matcher("SGBM", max_disp=64, threads=1)
    from las2.inference.protocol import Matcher
    from las2.inference.sgbm import SGBMMatcher

    assert isinstance(matcher, SGBMMatcher) and isinstance(matcher, Matcher) and matcher.model_name == "sgbm"
    assert matcher.weights_description.startswith("none (classical")
    assert 60 <= matcher.max_disparity <= 64  # the given search range, not the default 192 px
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (48, 96, 3), dtype=np.uint8)
    out = matcher.predict(left, np.roll(left, -8, axis=1))
    assert out.disparity.shape == (48, 96) and out.confidence is not None
    assert isinstance(build_matcher("sgbm", sgbm_range="gt"), GroundTruthRangeSGBM)
    with pytest.raises(InputError, match="without weights"):
        build_matcher("sgbm", weights="LAS2_S.pth")
    with pytest.raises(InputError, match="applies to --model sgbm only"):
        build_matcher("las2-s", weights=None, sgbm_range="gt")


def test_build_matcher_serves_onnx_files(tmp_path):
    pytest.importorskip("onnxruntime")
    with pytest.raises(InputError, match="drop --model"):
        build_matcher("las2-s", onnx=tmp_path / "x.onnx")
    with pytest.raises(InputError, match="precision"):
        build_matcher(str(tmp_path / "x.onnx"), precision="bf16")


def test_classical_names_and_sizes():
    assert is_classical("sgbm") and is_classical(" SGBM ") and not is_classical("las2-s")
    assert not is_classical(None) and not is_classical(torch.nn.Identity())
    assert size_multiple("sgbm") == 1 and size_multiple("las2-h") == 32


def test_weights_words_have_one_reading():
    assert weights_spec("random") is None and weights_spec("none") is None and weights_spec(None) is None
    assert weights_spec("default") == "default" and weights_spec("x.pth") == "x.pth"
    assert StereoMatcher("las2-s", weights="random", optimize=False).weights_description.startswith("random")


def test_one_device_resolver():
    from las2.train.distributed import resolve_device as train_device

    assert resolve_device("CPU") == "cpu" and resolve_torch_device("cpu") == torch.device("cpu")
    assert train_device("cpu") == torch.device("cpu")
    for bad in ("gpu", "cpu:1", "tpu"):
        with pytest.raises(InputError, match="unknown device"):
            resolve_device(bad)
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA is not available"):
            resolve_torch_device("cuda", local_rank=0)


@pytest.mark.parametrize("size", [(32, 32), (33, 70), (61, 95)])
def test_one_padding_rule_for_tensors_and_arrays(size):
    height, width = size
    rng = np.random.default_rng(height)
    image = rng.integers(0, 256, (height, width, 3)).astype(np.float32)
    padder = InputPadder(height, width)
    (tensor,) = padder.pad(torch.from_numpy(image).permute(2, 0, 1)[None])
    array = padder.pad_array(image)
    assert array.shape[:2] == padder.padded_size == tuple(tensor.shape[-2:])
    assert padder.padded_size[0] % 32 == 0 and padder.padded_size[1] % 32 == 0
    np.testing.assert_array_equal(tensor[0].permute(1, 2, 0).numpy(), array)
    np.testing.assert_array_equal(padder.unpad(array.transpose(2, 0, 1)).transpose(1, 2, 0), image)
