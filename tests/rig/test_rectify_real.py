"""Rectification on real pixels: MiddEval3 Motorcycle un-rectified by a known rig, then recovered by las2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from las2.cli import main
from las2.rig import StereoRectifier, read_calibration, vertical_offset

cv2 = pytest.importorskip("cv2")


def _load(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"))


def test_vertical_offset_measures_a_known_shift(motorcycle: Path) -> None:
    left, right = _load(motorcycle / "im0.png"), _load(motorcycle / "im1.png")
    base = vertical_offset(left, right)
    assert base.median < 0.4  # MiddEval3 lists dyavg 0.23 px for this pair
    shifted = cv2.warpAffine(right, np.float32([[1, 0, 0], [0, 1, 1.5]]), right.shape[1::-1], flags=cv2.INTER_CUBIC)
    offset = vertical_offset(left, shifted)  # content moves down by 1.5 px: y_right - y_left grows by 1.5
    assert offset.matches > 100 and offset.signed - base.signed == pytest.approx(1.5, abs=0.1)
    assert offset.median > 1.0


def test_las2_rectify_recovers_the_pair(distorted_motorcycle: dict, tmp_path: Path, capsys) -> None:
    d = distorted_motorcycle
    root, out = d["root"], tmp_path / "rect"
    before = vertical_offset(d["raw"]["left"], d["raw"]["right"])
    assert before.median > 5.0  # the synthetic rig is far from rectified
    rc = main(
        [
            "rectify",
            str(root / "left.png"),
            str(root / "right.png"),
            "--calib",
            str(root / "stereo.yaml"),
            "-o",
            str(out),
            "--lines",
            "32",
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    assert "before rectifying" in err and "las2: warning" not in err
    left, right = _load(out / "left" / "left.png"), _load(out / "right" / "left.png")
    after = vertical_offset(left, right)
    assert after.matches > 200 and after.median < 0.5
    valid = StereoRectifier(d["rig"]).valid_mask()
    assert np.abs(left.astype(float) - d["left"])[valid].mean() < 3.0  # the original left image, resampled twice
    from las2.rig.camera import read_intrinsics

    k = read_intrinsics(out / "calib.txt")  # the rectified pair, for `las2 predict --calib`
    assert k.baseline == pytest.approx(0.193, rel=1e-3) and k.doffs == 0.0
    assert (out / "left_lines.png").is_file() and (out / "rectification.yaml").is_file()


def test_wrong_calibration_warns_with_the_measured_offset(distorted_motorcycle: dict, tmp_path: Path, capsys) -> None:
    root = distorted_motorcycle["root"]
    rig = distorted_motorcycle["rig"]
    wrong = rig.__class__(rig.K1, rig.D1, rig.K2, rig.D2, np.eye(3), rig.T, rig.image_size)  # rotation ignored
    (tmp_path / "wrong.yaml").write_text(wrong.to_opencv_yaml())
    args = ["rectify", str(root / "left.png"), str(root / "right.png"), "--calib", str(tmp_path / "wrong.yaml")]
    assert main([*args, "-o", str(tmp_path / "a")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if line.startswith("las2: warning:")]
    assert len(warnings) == 1 and "vertical offset" in warnings[0]
    assert float(warnings[0].split(" still has ")[1].split(" px")[0]) > 1.0
    assert main([*args, "-o", str(tmp_path / "b"), "--max-offset", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("las2: error:") == 1 and "vertical offset" in err and not (tmp_path / "b").exists()


def _errors(tmp: Path, raw: Path) -> dict[str, tuple[str, str]]:
    from las2.rig.unrectified import make_rig

    good = make_rig(741, 497, 999.421, 0.193).to_opencv_yaml()
    cases = {
        "singular R": (
            good.replace("R: !!opencv-matrix", "R_old: !!opencv-matrix") + "R: [0, 0, 0, 0, 0, 0, 0, 0, 0]\n",
            "R is singular",
        ),
        "reflection R": (
            good.replace("R: !!opencv-matrix", "R_old: !!opencv-matrix") + "R: [1, 0, 0, 0, 1, 0, 0, 0, -1]\n",
            "not a rotation",
        ),
        "missing key": (good.replace("D2:", "D2_typo:"), "missing D2"),
        "no image size": (good.replace("image_size", "imsize"), "missing the image size"),
        "size mismatch": (good.replace("[ 741, 497 ]", "[ 1482, 994 ]"), "1482×994"),
        "not yaml": ("K1: [1, 2\n  : : :", "cannot parse"),
    }
    out = {}
    for name, (text, message) in cases.items():
        path = tmp / f"{name.replace(' ', '_')}.yaml"
        path.write_text(text)
        out[name] = (str(path), message)
    return out


@pytest.mark.parametrize(
    "case", ["singular R", "reflection R", "missing key", "no image size", "size mismatch", "not yaml"]
)
@pytest.mark.parametrize("command", ["rectify", "predict"])
def test_bad_calibration_one_error_line(
    case: str, command: str, distorted_motorcycle: dict, tmp_path: Path, capsys
) -> None:
    root = distorted_motorcycle["root"]
    calib, message = _errors(tmp_path, root)[case]
    out = tmp_path / "out"
    pair = [str(root / "left.png"), str(root / "right.png")]
    if command == "rectify":
        argv = ["rectify", *pair, "--calib", calib, "-o", str(out)]
    else:
        argv = ["predict", *pair, "--rectify", calib, "-o", str(out), "--model", "las2-s", "--weights", "random"]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    lines = [line for line in err.splitlines() if line.startswith("las2: error:")]
    assert len(lines) == 1 and message in lines[0], err
    assert "Traceback" not in err
    assert not out.exists() or not any(out.rglob("*"))


@pytest.mark.slow
def test_predict_rectify_matches_predict_on_the_original(
    distorted_motorcycle: dict, motorcycle: Path, tmp_path: Path
) -> None:
    """Shipped model: disparity of the distorted pair with --rectify vs of the original pair, within 0.5 px EPE."""
    from las2.data.formats import read_pfm
    from las2.outputs import read_ply

    root = distorted_motorcycle["root"]
    common = ["--model", "las2-s", "--device", "cpu", "--optimize"]
    assert (
        main(
            [
                "predict",
                str(motorcycle / "im0.png"),
                str(motorcycle / "im1.png"),
                "-o",
                str(tmp_path / "o"),
                "--save",
                "pfm",
                *common,
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "predict",
                str(root / "left.png"),
                str(root / "right.png"),
                "-o",
                str(tmp_path / "r"),
                "--rectify",
                str(root / "stereo.yaml"),
                "--save",
                "pfm,ply",
                *common,
            ]
        )
        == 0
    )
    original, rectified = read_pfm(tmp_path / "o" / "im0_disp.pfm"), read_pfm(tmp_path / "r" / "left_disp.pfm")
    rectifier = StereoRectifier(read_calibration(root / "stereo.yaml"))
    valid = rectifier.valid_mask("left") & rectifier.valid_mask("right")
    assert valid.mean() > 0.95
    epe = float(np.abs(rectified - original)[valid].mean())
    assert epe < 0.5, f"EPE {epe:.3f} px between predict --rectify on the distorted pair and predict on the original"
    # the point cloud is the rectified disparity through the rectification's Q (metric baseline from T)
    points, _ = read_ply(tmp_path / "r" / "left.ply")
    reference = cv2.reprojectImageTo3D(rectified, rectifier.Q).reshape(-1, 3)
    reference = reference[np.isfinite(reference).all(1) & (reference[:, 2] > 0)]
    assert len(points) == len(reference)
    np.testing.assert_allclose(np.median(points, 0), np.median(reference, 0), rtol=1e-4)
