"""`las2 predict` with --sbs, --rectify and --unrectify on a small synthetic rig (shipped model, 128×96 views)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rig_helpers import assert_one_line_errors

from las2.cli import main

cv2 = pytest.importorskip("cv2")


@pytest.mark.slow
def test_sbs_rectify_unrectify(tmp_path: Path, capsys) -> None:
    from las2.data.formats import read_pfm
    from las2.outputs import read_ply
    from las2.rig import StereoRectifier
    from las2.rig.unrectified import make_rig, unrectify_pair

    rng = np.random.default_rng(0)
    texture = cv2.resize(rng.integers(0, 255, (48, 72, 3), dtype=np.uint8), (148, 96), interpolation=cv2.INTER_CUBIC)
    left, right = texture[:, 14:142], texture[:, 4:132]  # 10 px disparity
    rig = make_rig(128, 96, focal=120.0, baseline=0.1)
    raw = unrectify_pair(np.ascontiguousarray(left), np.ascontiguousarray(right), rig)
    Image.fromarray(np.concatenate([raw["left"], raw["right"]], axis=1)).save(tmp_path / "frame.png")
    (tmp_path / "rig.yaml").write_text(rig.to_opencv_yaml())
    base = ["predict", "--sbs", str(tmp_path / "frame.png"), "--rectify", str(tmp_path / "rig.yaml")]
    model = ["--model", "las2-s", "--device", "cpu"]
    assert main([*base, "-o", str(tmp_path / "a"), "--save", "pfm", *model]) == 0
    err = capsys.readouterr().err
    assert "before rectifying" in err and "rectified f =" in err
    assert main([*base, "-o", str(tmp_path / "b"), "--unrectify", "--save", "pfm,png16,ply", *model]) == 0
    rectified = read_pfm(tmp_path / "a" / "frame_disp.pfm")
    back = read_pfm(tmp_path / "b" / "frame_disp.pfm")
    expected = StereoRectifier(rig).unrectify_disparity(rectified)
    np.testing.assert_allclose(back, expected, atol=1e-3)  # the same warp, NaN holes included
    holes = np.isnan(back)
    assert holes.any() and not holes.all()
    png16 = np.asarray(Image.open(tmp_path / "b" / "frame_disp.png"))
    assert (png16[holes] == 0).all() and (png16[~holes] > 0).mean() > 0.9
    points, _ = read_ply(tmp_path / "b" / "frame.ply")  # the point cloud stays in the rectified frame
    assert len(points) == int((np.isfinite(rectified) & (rectified > 0)).sum())


def test_sbs_and_rig_option_errors(tmp_path: Path, capsys) -> None:
    Image.fromarray(np.zeros((64, 129, 3), np.uint8)).save(tmp_path / "odd.png")
    Image.fromarray(np.zeros((64, 128, 3), np.uint8)).save(tmp_path / "even.png")
    cases = [
        (["--sbs", str(tmp_path / "odd.png")], "even width"),
        ([str(tmp_path / "even.png")], "RIGHT is missing"),
        (["--sbs", str(tmp_path / "even.png"), str(tmp_path / "even.png")], "not LEFT and RIGHT"),
        ([str(tmp_path / "even.png"), str(tmp_path / "even.png"), "--unrectify"], "--unrectify needs --rectify"),
        (["--sbs", str(tmp_path / "even.png"), "--rectify", str(tmp_path / "none.yaml")], "not found"),
    ]
    assert_one_line_errors(main, cases, tmp_path / "out", capsys)
