"""File formats: PFM, 16-bit PNG, the generic disparity encodings, calibration, images (each dataset's own
encoding is tested in ``tests/data/readers/test_encodings.py``)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from PIL import Image

from las2.data import formats
from las2.errors import DatasetError


def _ramp(h: int = 5, w: int = 7) -> np.ndarray:
    return (np.arange(h * w, dtype=np.float32).reshape(h, w) * 0.37 + 0.5).astype(np.float32)


# ---------------------------------------------------------------------------------------------------- PFM


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("channels", [1, 3])
def test_pfm_roundtrip(tmp_path, little_endian, channels):
    arr = _ramp()
    if channels == 3:
        arr = np.stack([arr, -arr, arr * 2], axis=-1)
    arr[0, 0] = np.inf
    arr[1, 2] = np.nan
    p = tmp_path / "x.pfm"
    formats.write_pfm(p, arr, little_endian=little_endian)
    back = formats.read_pfm(p)
    assert back.dtype == np.float32 and back.shape == arr.shape
    np.testing.assert_array_equal(back, arr)  # NaN positions compare equal in assert_array_equal


def test_pfm_layout_on_disk(tmp_path):
    """Header tag, scale sign = byte order, rows bottom-to-top."""
    arr = _ramp(2, 3)
    p = tmp_path / "le.pfm"
    formats.write_pfm(p, arr, little_endian=True)
    data = p.read_bytes()
    header = b"Pf\n3 2\n-1.0\n"
    assert data.startswith(header)
    first = struct.unpack("<3f", data[len(header) : len(header) + 12])
    np.testing.assert_allclose(first, arr[-1])  # bottom row stored first

    # a hand-written big-endian file with a Middlebury-style scale magnitude (ignored)
    be = b"Pf\n3 2\n0.003922\n" + np.ascontiguousarray(arr[::-1]).astype(">f4").tobytes()
    (tmp_path / "be.pfm").write_bytes(be)
    np.testing.assert_array_equal(formats.read_pfm(tmp_path / "be.pfm"), arr)


def test_pfm_disparity_marks_non_finite_invalid(tmp_path):
    arr = _ramp()
    arr[2, 3] = np.inf
    arr[4, 4] = np.nan
    formats.write_pfm(tmp_path / "d.pfm", arr)
    disp, valid = formats.read_encoded(tmp_path / "d.pfm", formats.PFM_DISPARITY)
    assert not valid[2, 3] and not valid[4, 4] and valid.sum() == arr.size - 2
    assert disp[2, 3] == 0 and disp[4, 4] == 0
    np.testing.assert_array_equal(disp[valid], arr[valid])


def test_pfm_errors(tmp_path):
    p = tmp_path / "t.pfm"
    formats.write_pfm(p, _ramp(20, 20))
    p.write_bytes(p.read_bytes()[:-10])
    with pytest.raises(DatasetError, match="truncated PFM.*t.pfm"):
        formats.read_pfm(p)
    (tmp_path / "bad.pfm").write_bytes(b"P6\n3 2\n255\n" + b"\0" * 18)
    with pytest.raises(DatasetError, match="bad.pfm"):
        formats.read_pfm(tmp_path / "bad.pfm")
    with pytest.raises(DatasetError, match="not found"):
        formats.read_pfm(tmp_path / "missing.pfm")


# ------------------------------------------------------------------------------------------ 16-bit PNG


def test_png_uint16_roundtrip_and_no_8bit_conversion(tmp_path):
    raw = np.array([[0, 1, 255], [256, 40000, 65535]], dtype=np.uint16)
    formats.write_png_uint16(tmp_path / "a.png", raw)
    assert Image.open(tmp_path / "a.png").mode.startswith("I")
    np.testing.assert_array_equal(formats.read_png_uint16(tmp_path / "a.png"), raw)
    formats.write_image(tmp_path / "rgb.png", np.zeros((2, 3, 3), np.uint8))
    with pytest.raises(DatasetError, match="16-bit"):
        formats.read_png_uint16(tmp_path / "rgb.png")


# -------------------------------------------------------------------------------------------- calibration


def test_calib_roundtrip(tmp_path):
    text = (
        "cam0=[999.421 0 294.182; 0 999.421 252.932; 0 0 1]\ncam1=[999.421 0 326.96; 0 999.421 252.932; 0 0 1]\n"
        "doffs=32.778\nbaseline=193.001\nwidth=741\nheight=497\nndisp=70\nisint=0\nvmin=7\nvmax=65\n"
    )
    (tmp_path / "calib.txt").write_text(text)
    c = formats.read_calib(tmp_path / "calib.txt")
    assert c["cam0"].shape == (3, 3) and c["cam0"][0, 0] == pytest.approx(999.421)
    assert c["cam1"][0, 2] - c["cam0"][0, 2] == pytest.approx(c["doffs"], abs=1e-3)
    assert c["width"] == 741 and isinstance(c["width"], int) and c["baseline"] == pytest.approx(193.001)
    formats.write_calib(tmp_path / "c2.txt", c)
    c2 = formats.read_calib(tmp_path / "c2.txt")
    assert c2.keys() == c.keys()
    np.testing.assert_allclose(c2["cam1"], c["cam1"])
    (tmp_path / "bad.txt").write_text("cam0=[1 2; 3 4]\n")
    with pytest.raises(DatasetError, match="bad.txt"):
        formats.read_calib(tmp_path / "bad.txt")


def test_kitti_calib(tmp_path):
    text = "P2: 7.2e2 0 6.1e2 4.4e1 0 7.2e2 1.7e2 0.2 0 0 1 2.7e-3\nR0_rect: 1 0 0 0 1 0 0 0 1\n"
    (tmp_path / "c.txt").write_text(text + "calib_time: 09-Jan-2012 13:57:47\n")
    c = formats.read_kitti_calib(tmp_path / "c.txt")
    assert c["P2"].shape == (3, 4) and c["P2"][0, 0] == 720 and c["R0_rect"].shape == (3, 3)
    assert c["calib_time"].startswith("09-Jan")


# ------------------------------------------------------------------------------------------------- images


def test_read_image_modes(tmp_path):
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (6, 9, 3), dtype=np.uint8)
    gray = rng.integers(0, 256, (6, 9), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    Image.fromarray(np.dstack([rgb, np.full((6, 9), 7, np.uint8)])).save(tmp_path / "rgba.png")
    Image.fromarray(gray).save(tmp_path / "gray.png")
    Image.fromarray(rgb).convert("P").save(tmp_path / "pal.png")
    formats.write_png_uint16(tmp_path / "g16.png", gray.astype(np.uint16) * 257)
    xx, yy = np.meshgrid(np.arange(9) * 20, np.arange(6) * 30)
    smooth = np.dstack([xx, yy, np.full((6, 9), 90)]).astype(np.uint8)
    formats.write_image(tmp_path / "rgb.jpg", smooth)
    for name, expect in (("rgb.png", rgb), ("rgba.png", rgb), ("gray.png", np.dstack([gray] * 3)),
                         ("g16.png", np.dstack([gray] * 3))):  # fmt: skip
        out = formats.read_image(tmp_path / name)
        assert out.dtype == np.uint8 and out.shape == (6, 9, 3), name
        np.testing.assert_array_equal(out, expect, err_msg=name)
    pal = formats.read_image(tmp_path / "pal.png")
    assert pal.shape == (6, 9, 3) and pal.dtype == np.uint8
    jpg = formats.read_image(tmp_path / "rgb.jpg")
    assert jpg.shape == (6, 9, 3) and np.abs(jpg.astype(int) - smooth).mean() < 8


def test_read_image_errors(tmp_path):
    formats.write_image(tmp_path / "ok.png", np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8))
    data = (tmp_path / "ok.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="cut.png"):
        formats.read_image(tmp_path / "cut.png")
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    with pytest.raises(DatasetError, match="junk.png"):
        formats.read_image(tmp_path / "junk.png")
    with pytest.raises(DatasetError, match="no such file"):
        formats.read_image(tmp_path / "nope.png")
