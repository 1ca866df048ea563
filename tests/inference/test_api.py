"""las2.StereoMatcher: input types, padding, cropping, confidence, batches and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import las2
from las2.errors import InputError
from las2.inference.api import InputPadder


@pytest.fixture(scope="module")
def matcher() -> las2.StereoMatcher:
    torch.manual_seed(0)
    return las2.StereoMatcher("las2-s", weights=None, device="cpu")


@pytest.fixture(scope="module")
def pair() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (70, 100, 3), dtype=np.uint8)
    right = np.roll(left, -5, axis=1)
    return left, right


@pytest.mark.parametrize("size", [(375, 1242), (33, 65), (32, 32), (70, 100)])
def test_any_size_is_padded_and_cropped_back(matcher, size: tuple[int, int]) -> None:
    rng = np.random.default_rng(1)
    left = rng.integers(0, 256, (*size, 3), dtype=np.uint8)
    result = matcher.predict(left, left)
    assert result.disparity.shape == size and result.disparity.dtype == np.float32
    assert result.confidence.shape == size and result.confidence.dtype == np.float32
    assert np.isfinite(result.disparity).all()
    assert result.confidence.min() >= 0.0 and result.confidence.max() <= 1.0


def test_padding_matches_manual_replicate_pad(matcher, pair) -> None:
    left, right = pair
    result = matcher.predict(left, right)
    lt = torch.from_numpy(left).permute(2, 0, 1)[None].float()
    rt = torch.from_numpy(right).permute(2, 0, 1)[None].float()
    # 70×100 → 96×128: 26 rows (13 top, 13 bottom), 28 columns (14 left, 14 right)
    padder = InputPadder(70, 100)
    assert padder.pads == (14, 14, 13, 13)
    lp = torch.nn.functional.pad(lt, (14, 14, 13, 13), mode="replicate")
    rp = torch.nn.functional.pad(rt, (14, 14, 13, 13), mode="replicate")
    with torch.no_grad():
        full = matcher.model(lp, rp, test_mode=True)
    np.testing.assert_allclose(result.disparity, full[0, 0, 13:83, 14:114].numpy(), atol=1e-5)


def test_padder_uneven_split() -> None:
    padder = InputPadder(33, 65)
    assert padder.pads == (15, 16, 15, 16)
    x = torch.arange(33 * 65, dtype=torch.float32).view(1, 1, 33, 65)
    (padded,) = padder.pad(x)
    assert padded.shape == (1, 1, 64, 96)
    assert torch.equal(padder.unpad(padded), x)


def test_input_types_agree(matcher, pair, tmp_path: Path) -> None:
    left, right = pair
    expected = matcher.predict(left, right).disparity
    Image.fromarray(left).save(tmp_path / "l.png")
    Image.fromarray(right).save(tmp_path / "r.png")
    variants = {
        "path": (tmp_path / "l.png", str(tmp_path / "r.png")),
        "pil": (Image.fromarray(left), Image.fromarray(right)),
        "tensor": (torch.from_numpy(left).permute(2, 0, 1).float(), torch.from_numpy(right).permute(2, 0, 1)),
        "rgba": (np.dstack([left, np.full(left.shape[:2], 255, np.uint8)]), right),
        "uint16": (left.astype(np.uint16) * 257, right.astype(np.uint16) * 257),
        "float": (left.astype(np.float32), right.astype(np.float64)),
    }
    for name, (lv, rv) in variants.items():
        np.testing.assert_allclose(matcher.predict(lv, rv).disparity, expected, atol=1e-3, err_msg=name)


def test_grayscale_is_expanded(matcher, pair, tmp_path: Path) -> None:
    gray_l, gray_r = pair[0][..., 0], pair[1][..., 0]
    expected = matcher.predict(np.dstack([gray_l] * 3), np.dstack([gray_r] * 3)).disparity
    np.testing.assert_allclose(matcher.predict(gray_l, gray_r).disparity, expected, atol=1e-5)
    Image.fromarray(gray_l).save(tmp_path / "g.png")
    Image.fromarray(gray_r.astype(np.uint16) * 257).save(tmp_path / "g16.png")
    np.testing.assert_allclose(matcher.predict(tmp_path / "g.png", tmp_path / "g16.png").disparity, expected, atol=1e-3)


def test_batch_equals_single(matcher, pair) -> None:
    left, right = pair
    other = np.ascontiguousarray(left[:, ::-1])
    batch = matcher.predict_batch([left, other], [right, other])
    assert len(batch) == 2
    np.testing.assert_allclose(batch[0].disparity, matcher.predict(left, right).disparity, atol=1e-4)
    np.testing.assert_allclose(batch[1].disparity, matcher.predict(other, other).disparity, atol=1e-4)


def test_confidence_is_high_for_a_sharp_peak() -> None:
    from las2.models.confidence import quarter_confidence

    logits = torch.full((1, 48, 1, 3), -30.0)
    logits[0, 10, 0, 0] = 30.0  # one sharp peak
    logits[0, :, 0, 1] = 0.0  # flat
    logits[0, [5, 30], 0, 2] = 30.0  # two equal peaks 25 hypotheses apart
    prob = torch.softmax(logits, 1)
    disp = (prob * torch.arange(48.0).view(1, -1, 1, 1)).sum(1, keepdim=True)
    for column in range(3):  # one pixel at a time (the map is smoothed over neighbours)
        conf = quarter_confidence(prob[..., column : column + 1], disp[..., column : column + 1]).item()
        assert (conf > 0.99) if column == 0 else (conf < 1e-4)


@pytest.mark.parametrize(
    ("left", "right", "message"),
    [
        (np.zeros((64, 64, 3), np.uint8), np.zeros((64, 80, 3), np.uint8), "differ in size"),
        (np.zeros((20, 64, 3), np.uint8), np.zeros((20, 64, 3), np.uint8), "at least 32"),
        (np.zeros((64, 64, 2), np.uint8), np.zeros((64, 64, 2), np.uint8), "unexpected image shape"),
        ("/nonexistent/left.png", "/nonexistent/right.png", "no such file"),
    ],
)
def test_bad_input(matcher, left, right, message: str) -> None:
    with pytest.raises(InputError, match=message):
        matcher.predict(left, right)


def test_not_an_image_and_truncated_png(matcher, pair, tmp_path: Path) -> None:
    text = tmp_path / "notes.png"
    text.write_text("hello")
    with pytest.raises(InputError, match="not an image"):
        matcher.predict(text, text)
    Image.fromarray(pair[0]).save(tmp_path / "full.png")
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated"):
        matcher.predict(tmp_path / "cut.png", tmp_path / "full.png")


def test_default_weights_warn_when_none_ship() -> None:
    from las2.models.pretrained import default_weights

    if default_weights("las2-l") is not None:
        pytest.skip("trained LAS2-L weights ship with this build")
    with pytest.warns(UserWarning, match="no trained weights"):
        m = las2.StereoMatcher("las2-l")
    assert m.weights_description.startswith("random")


def test_bad_options() -> None:
    with pytest.raises(InputError, match="iters"):
        las2.StereoMatcher("las2-s", weights=None, iters=0)
    with pytest.raises(InputError, match="unknown model"):
        las2.StereoMatcher("las2-q", weights=None)


def test_import_is_light() -> None:
    import subprocess
    import sys

    code = "import sys, las2; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_optimized_matcher_matches_reference(pair) -> None:
    torch.manual_seed(0)
    model = las2.create_model("las2-s")
    state = {k: v.clone() for k, v in model.state_dict().items()}
    reference = las2.StereoMatcher(model, device="cpu")
    fast_model = las2.create_model("las2-s", weights=state)
    fast = las2.StereoMatcher(fast_model, device="cpu", optimize=True)
    left, right = pair
    a, b = reference.predict(left, right), fast.predict(left, right)
    np.testing.assert_allclose(b.disparity, a.disparity, atol=1e-3)
    np.testing.assert_allclose(b.confidence, a.confidence, atol=1e-3)


def test_uint8_views_reach_the_network_as_uint8(matcher, pair) -> None:
    """8-bit views go to a LAS2 network as uint8 (a quarter of the memory of float32 copies) and give exactly
    the disparity of the same pixels as float32; a network that does not normalise its input gets float32."""
    left, right = pair
    seen: list[torch.dtype] = []
    normalizer = matcher.model.model.normalize  # the optimized copy's ImageNormalizer
    handle = normalizer.register_forward_pre_hook(lambda module, args: seen.append(args[0].dtype))
    try:
        from_uint8 = matcher.predict(left, right)
        from_float = matcher.predict(left.astype(np.float32), right.astype(np.float32))
    finally:
        handle.remove()
    calls = 3 if matcher.model.model.renormalize_left else 2  # left, right (and left again for the context head)
    assert seen == [torch.uint8] * calls + [torch.float32] * calls
    np.testing.assert_array_equal(from_uint8.disparity, from_float.disparity)
    np.testing.assert_array_equal(from_uint8.confidence, from_float.confidence)

    class Plain(torch.nn.Module):  # convolves the raw input: needs float
        def __init__(self) -> None:
            super().__init__()
            self.conv = torch.nn.Conv2d(3, 1, 1)

        def forward(self, left, right, test_mode=True):
            return self.conv(left)

    plain = las2.StereoMatcher(Plain(), weights=None, optimize=False)
    assert plain.predict(left, right).disparity.shape == left.shape[:2]


def test_first_call_at_each_size_compacts_the_heap(pair, monkeypatch) -> None:
    """The first CPU call at each padded input size (the one that creates oneDNN's lasting state) runs inside
    ``compact_heap``; later calls at that size do not."""
    import contextlib

    import las2.deploy.runtime as runtime

    entered: list[int] = []

    @contextlib.contextmanager
    def recording_compact_heap():
        entered.append(1)
        yield

    monkeypatch.setattr(runtime, "compact_heap", recording_compact_heap)
    matcher = las2.StereoMatcher(PlainDisparity(), weights=None, optimize=False)
    left, right = pair
    matcher.predict(left, right)
    matcher.predict(left, right)
    assert len(entered) == 1
    matcher.predict(left[:40], right[:40])  # 40 rows pad to 64: a new size
    matcher.predict(left[:60], right[:60])  # 60 rows pad to 64 as well
    assert len(entered) == 2
    matcher.predict_batch([left, left], [right, right])  # batch of two: a new input shape
    assert len(entered) == 3


class PlainDisparity(torch.nn.Module):
    """A constant-zero 'disparity' network: enough for the matcher's bookkeeping."""

    def forward(self, left: torch.Tensor, right: torch.Tensor, test_mode: bool = True) -> torch.Tensor:
        return left[:, :1].float() * 0


def test_predict_without_confidence_gives_the_same_disparity(matcher, pair) -> None:
    """``confidence=False`` runs the disparity-only forward: the same disparity, no confidence map; also with
    ``scale``, in batches and for the classical matcher."""
    left, right = pair
    full = matcher.predict(left, right)
    bare = matcher.predict(left, right, confidence=False)
    assert bare.confidence is None and full.confidence is not None
    np.testing.assert_array_equal(bare.disparity, full.disparity)
    scaled = matcher.predict(left, right, scale=0.5, confidence=False)
    assert scaled.confidence is None
    np.testing.assert_array_equal(scaled.disparity, matcher.predict(left, right, scale=0.5).disparity)
    batch = matcher.predict_batch([left, left], [right, right], confidence=False)
    assert [r.confidence for r in batch] == [None, None]
    np.testing.assert_array_equal(batch[0].disparity, matcher.predict_batch([left, left], [right, right])[0].disparity)
    with pytest.warns(FutureWarning, match="StereoMatcher\\('sgbm'\\) is deprecated"):
        sgbm = las2.StereoMatcher("sgbm")
    assert sgbm.predict(left, right, confidence=False).confidence is None
    np.testing.assert_array_equal(
        sgbm.predict(left, right, confidence=False).disparity, sgbm.predict(left, right).disparity
    )
