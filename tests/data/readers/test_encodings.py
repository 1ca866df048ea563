"""Every disparity encoding by name (``las2.data.readers.DISPARITY_ENCODINGS``): write/read round trips, known
values from the datasets' documentation, and errors."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from las2.data import formats
from las2.data.readers import DISPARITY_ENCODINGS, read_disparity, write_disparity
from las2.errors import DatasetError


def test_kitti_png_values(tmp_path):
    disp = np.array([[0.0, 1.0, 10.5], [100.25, 255.99, -3.0]], dtype=np.float32)
    write_disparity(tmp_path / "k.png", disp, "kitti")
    raw = formats.read_png_uint16(tmp_path / "k.png")
    np.testing.assert_array_equal(raw, [[0, 256, 2688], [25664, 65533, 0]])
    back, valid = read_disparity(tmp_path / "k.png", "kitti")
    np.testing.assert_array_equal(valid, [[False, True, True], [True, True, False]])
    np.testing.assert_allclose(back[valid], disp[valid], atol=0.5 / 256)


_PARAMS = {
    "fallingthings": {"fx": 768.1605834960938, "baseline": 0.06},
    "vkitti2": {"fx": 725.0087, "baseline": 0.532725},
    "tartanair": {"fx": 320.0, "baseline": 0.25},
    "dynamic-replica": {"fx_baseline": 60.0},
    "uasol": {"fx": 700.0, "baseline": 0.12},
}
# (absolute, relative) tolerance after a write/read round trip, from each encoding's quantisation
_TOL = {
    "pfm": (0, 0), "npy": (0, 0), "kitti": (0.5 / 256, 0), "drivingstereo-half": (0.5 / 256, 0),
    "drivingstereo-full": (0.5 / 128, 0), "instereo2k": (0.005, 0), "crestereo": (0.5 / 32, 0),
    "fsd": (0.0005, 0), "fallingthings": (0, 2e-3), "vkitti2": (0, 3e-3), "tartanair": (0, 1e-6),
    "dynamic-replica": (0, 1e-3), "uasol": (0, 2e-3),
}  # fmt: skip


@pytest.mark.parametrize("encoding", sorted(DISPARITY_ENCODINGS))
def test_encoding_roundtrip(tmp_path, encoding):
    rng = np.random.default_rng(0)
    disp = rng.uniform(8, 190, (12, 17)).astype(np.float32)
    valid = rng.random((12, 17)) > 0.2
    ext = ".npy" if encoding in ("npy", "tartanair") else ".pfm" if encoding == "pfm" else ".png"
    p = tmp_path / f"gt{ext}"
    params = _PARAMS.get(encoding, {})
    write_disparity(p, disp, encoding, valid=valid, **params)
    back, bvalid = read_disparity(p, encoding, **params)
    assert back.dtype == np.float32 and bvalid.dtype == bool and back.shape == disp.shape
    if encoding == "tartanair":  # TartanAir has no invalid marker: sky is a far depth (tiny disparity)
        assert (back[~valid] < 0.01).all()
        bvalid = bvalid & valid
    else:
        assert (back[~bvalid] == 0).all()
    np.testing.assert_array_equal(bvalid, valid)
    atol, rtol = _TOL[encoding]
    np.testing.assert_allclose(back[valid], disp[valid], atol=atol + 3e-5, rtol=rtol)  # + float32 rounding


def test_encoding_known_values(tmp_path):
    # FSD: base 255, /1000
    Image.fromarray(np.array([[[1, 2, 3], [0, 0, 0]]], dtype=np.uint8)).save(tmp_path / "fsd.png")
    d, v = read_disparity(tmp_path / "fsd.png", "fsd")
    np.testing.assert_allclose(d, [[(65025 + 2 * 255 + 3) / 1000, 0]], rtol=1e-6)
    assert v.tolist() == [[True, False]]
    # FallingThings: raw 6000 = 0.6 m; d = fx * 0.06 / 0.6; raw 0 = invalid
    formats.write_png_uint16(tmp_path / "fat.png", np.array([[6000, 0]], dtype=np.uint16))
    d, v = read_disparity(tmp_path / "fat.png", "fallingthings", fx=768.16)
    np.testing.assert_allclose(d[0, 0], 768.16 * 0.06 / 0.6, rtol=1e-5)
    assert v.tolist() == [[True, False]]
    # VKITTI2: cm; 65535 = sky = invalid
    formats.write_png_uint16(tmp_path / "vk.png", np.array([[1000, 65535]], dtype=np.uint16))
    d, v = read_disparity(tmp_path / "vk.png", "vkitti2", fx=725.0087, baseline=0.532725)
    np.testing.assert_allclose(d[0, 0], 725.0087 * 0.532725 / 10.0, rtol=1e-5)
    assert v.tolist() == [[True, False]]
    # Dynamic Replica: the 16-bit words are float16 bit patterns (0x4000 = 2.0); depth 0 invalid
    formats.write_png_uint16(tmp_path / "dr.png", np.array([[0x4000, 0]], dtype=np.uint16))
    d, v = read_disparity(tmp_path / "dr.png", "dynamic-replica", fx_baseline=10.0)
    np.testing.assert_allclose(d[0, 0], 5.0)
    assert v.tolist() == [[True, False]]
    # InStereo2K /100, CREStereo /32, DrivingStereo full /128
    formats.write_png_uint16(tmp_path / "u.png", np.array([[12345]], dtype=np.uint16))
    for enc, scale in (("instereo2k", 100), ("crestereo", 32), ("drivingstereo-full", 128), ("kitti", 256)):
        np.testing.assert_allclose(read_disparity(tmp_path / "u.png", enc)[0], [[12345 / scale]], rtol=1e-6)


def test_encoding_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown disparity encoding"):
        read_disparity(tmp_path / "x.png", "nope")
    formats.write_png_uint16(tmp_path / "x.png", np.ones((2, 2), np.uint16))
    with pytest.raises(ValueError, match="fx"):
        read_disparity(tmp_path / "x.png", "fallingthings")
    (tmp_path / "bad.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(DatasetError, match="bad.npy"):
        read_disparity(tmp_path / "bad.npy", "npy")
