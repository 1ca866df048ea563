"""One image reader, one 16-bit rule: predict and eval feed the model the same pixels from the same file."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from las2.data import formats
from las2.data.readers import build_dataset
from las2.inference.api import StereoMatcher
from las2.inference.image_input import load_image, read_image, sixteen_to_eight_bit, to_rgb


class _Recorder(nn.Module):
    """A stand-in network that keeps the left image it was given (B×3×H×W, 0..255) and returns zeros."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[torch.Tensor] = []

    def forward(self, left: torch.Tensor, right: torch.Tensor, test_mode: bool = True) -> torch.Tensor:
        self.seen.append(left.clone())
        return torch.zeros_like(left[:, :1])


def _write_16bit_pair(folder, rng):
    """A pair folder (``<root>/<pair>/im0.png, im1.png``) of 16-bit grayscale PNGs whose values are not
    multiples of 257 (so a scale-only rule and a rounding rule give different pixels)."""
    pair = folder / "p0"
    pair.mkdir(parents=True)
    values = rng.integers(0, 65536, (48, 64), dtype=np.uint16)
    values[0, :4] = (0, 128, 65535, 257 * 100 + 128)  # the rounding edges
    formats.write_png_uint16(pair / "im0.png", values)
    formats.write_png_uint16(pair / "im1.png", values[:, ::-1].copy())
    return pair, values


def test_sixteen_bit_rule_is_rounding_by_257():
    v = np.array([0, 128, 129, 257, 385, 386, 65535, 70000, -5])
    np.testing.assert_array_equal(sixteen_to_eight_bit(v), [0, 0, 1, 1, 1, 2, 255, 255, 0])


def test_predict_and_eval_read_the_same_pixels_from_a_16bit_png(tmp_path):
    pair, values = _write_16bit_pair(tmp_path / "root", np.random.default_rng(3))
    expected = np.repeat(np.round(values / 257.0).astype(np.uint8)[..., None], 3, axis=2)

    # eval / training: every dataset reads its images with formats.read_image
    sample = build_dataset("folder", tmp_path / "root")[0]
    np.testing.assert_array_equal(sample["left"], expected)
    np.testing.assert_array_equal(formats.read_image(pair / "im0.png"), expected)
    # predict / the Python API: paths, and 16-bit arrays given directly
    np.testing.assert_array_equal(to_rgb(pair / "im0.png"), expected.astype(np.float32))
    np.testing.assert_array_equal(to_rgb(values), expected.astype(np.float32))
    np.testing.assert_array_equal(load_image(pair / "im0.png"), read_image(pair / "im0.png").astype(np.float32))

    # what the network sees: StereoMatcher.predict on the file vs on the dataset sample (what las2 eval passes)
    recorder = _Recorder()
    matcher = StereoMatcher(recorder, weights=None, optimize=False)
    matcher.predict(pair / "im0.png", pair / "im1.png")
    matcher.predict(sample["left"], sample["right"])
    assert len(recorder.seen) == 2
    assert torch.equal(recorder.seen[0], recorder.seen[1])


def test_one_reader_reports_bad_files_in_one_sentence(tmp_path):
    from las2.errors import DatasetError, InputError

    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(InputError, match="not an image file: .*junk.png"):
        to_rgb(tmp_path / "junk.png")
    with pytest.raises(DatasetError, match="not an image file: .*junk.png"):
        formats.read_image(tmp_path / "junk.png")
    with pytest.raises(InputError, match="no such file"):
        read_image(tmp_path / "missing.png")


def test_keep_uint8_keeps_eight_bit_sources_and_their_values(tmp_path):
    """``keep_uint8``: files, PIL images, uint8/uint16 arrays and uint8 tensors give uint8 with the pixels of
    the float32 default; float input stays float32."""
    from PIL import Image

    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, (40, 48, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "a.png")
    sources = {
        "file": tmp_path / "a.png",
        "pil": Image.fromarray(rgb),
        "uint8": rgb,
        "uint16": rgb.astype(np.uint16) * 257,
        "tensor": torch.from_numpy(rgb).permute(2, 0, 1),
        "grey": rgb[..., 0],
    }
    for name, source in sources.items():
        compact, default = to_rgb(source, keep_uint8=True), to_rgb(source)
        assert compact.dtype == np.uint8 and default.dtype == np.float32, name
        assert compact.shape == default.shape == (40, 48, 3), name
        np.testing.assert_array_equal(compact.astype(np.float32), default, err_msg=name)
    assert to_rgb(rgb.astype(np.float32), keep_uint8=True).dtype == np.float32
    assert to_rgb(torch.from_numpy(rgb).permute(2, 0, 1).float(), keep_uint8=True).dtype == np.float32
