"""`las2 predict` and `las2 demo` end to end, and every bad input of the core issue."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from las2.cli import main
from las2.data.formats import read_pfm
from las2.outputs import read_ply


def test_predict_all_outputs_on_middlebury(motorcycle: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    rc = main(
        [
            "predict",
            str(motorcycle / "im0.png"),
            str(motorcycle / "im1.png"),
            "-o",
            str(out),
            "--model",
            "las2-s",
            "--weights",
            "random",
            "--device",
            "cpu",
            "--save",
            "pfm,png16,npy,color,conf,ply",
            "--calib",
            str(motorcycle / "calib.txt"),
            "--max-depth",
            "50",
        ]
    )
    assert rc == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["im0.ply", "im0_color.png", "im0_conf.png", "im0_disp.npy", "im0_disp.pfm", "im0_disp.png"]
    disp = read_pfm(out / "im0_disp.pfm")
    assert disp.shape == (497, 741) and disp.dtype == np.float32
    np.testing.assert_array_equal(np.load(out / "im0_disp.npy"), disp)
    png16 = np.asarray(Image.open(out / "im0_disp.png"))
    np.testing.assert_allclose(png16 / 256.0, disp, atol=1 / 512 + 1e-6)
    color = np.asarray(Image.open(out / "im0_color.png"))
    assert color.shape == (497, 741, 3)
    assert np.asarray(Image.open(out / "im0_conf.png")).shape == (497, 741)
    points, colors = read_ply(out / "im0.ply")
    assert len(points) > 0 and points.shape[1] == 3 and colors.shape == points.shape
    assert (points[:, 2] > 0).all() and (points[:, 2] <= 50).all()


def test_ply_geometry_from_explicit_intrinsics(tmp_path: Path) -> None:
    from las2.rig.camera import StereoIntrinsics, disparity_to_points

    disp = np.full((4, 5), 10.0, np.float32)
    disp[0, 0] = 0.0  # no depth: dropped
    k = StereoIntrinsics(fx=100.0, fy=100.0, cx=2.0, cy=1.5, baseline=0.5, doffs=0.0)
    points, index = disparity_to_points(disp, k)
    assert len(points) == 19 and 0 not in index
    np.testing.assert_allclose(points[:, 2], 5.0)  # 100 * 0.5 / 10
    p = points[list(index).index(4 * 5 - 1)]  # pixel (v=3, u=4)
    np.testing.assert_allclose(p, [(4 - 2) * 5 / 100, (3 - 1.5) * 5 / 100, 5.0], rtol=1e-6)


def test_middlebury_calib_is_read_in_metres(motorcycle: Path) -> None:
    from las2.rig.camera import read_intrinsics

    k = read_intrinsics(motorcycle / "calib.txt")
    text = (motorcycle / "calib.txt").read_text()
    baseline_mm = float(next(line.split("=")[1] for line in text.splitlines() if line.startswith("baseline")))
    assert k.baseline == pytest.approx(baseline_mm / 1000)
    assert k.fx > 100 and k.doffs >= 0


def test_kitti_calib(tmp_path: Path) -> None:
    from las2.rig.camera import read_intrinsics

    calib = tmp_path / "000000.txt"
    p2 = [721.5377, 0, 609.5593, 44.85728, 0, 721.5377, 172.854, 0.2163791, 0, 0, 1, 0.002745884]
    p3 = [721.5377, 0, 609.5593, -339.5242, 0, 721.5377, 172.854, 2.199936, 0, 0, 1, 0.002729905]
    calib.write_text("P2: " + " ".join(map(str, p2)) + "\nP3: " + " ".join(map(str, p3)) + "\n")
    k = read_intrinsics(calib)
    assert k.fx == pytest.approx(721.5377) and k.cy == pytest.approx(172.854)
    assert k.baseline == pytest.approx((44.85728 + 339.5242) / 721.5377)  # ~0.533 m


def test_directory_and_glob_inputs(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        for i in range(2):
            Image.fromarray(rng.integers(0, 255, (40, 70, 3), dtype=np.uint8)).save(tmp_path / side / f"f{i}.png")
    base = ["--model", "las2-s", "--weights", "random", "--device", "cpu", "--save", "npy"]
    assert main(["predict", str(tmp_path / "left"), str(tmp_path / "right"), "-o", str(tmp_path / "o1"), *base]) == 0
    assert sorted(p.name for p in (tmp_path / "o1").iterdir()) == ["f0_disp.npy", "f1_disp.npy"]
    globs = [str(tmp_path / "left" / "*.png"), str(tmp_path / "right" / "*.png")]
    assert main(["predict", *globs, "-o", str(tmp_path / "o2"), *base]) == 0
    assert len(list((tmp_path / "o2").iterdir())) == 2


@pytest.mark.parametrize("save, asked", [("npy", False), ("npy,conf", True)])
def test_confidence_is_computed_only_when_written(save: str, asked: bool, tmp_path: Path, monkeypatch) -> None:
    import las2

    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        Image.fromarray(rng.integers(0, 255, (40, 70, 3), dtype=np.uint8)).save(tmp_path / f"{side}.png")
    seen: list[bool] = []
    predict = las2.StereoMatcher.predict

    def recording_predict(self, *args, confidence: bool = True, **kwargs):
        seen.append(confidence)
        return predict(self, *args, confidence=confidence, **kwargs)

    monkeypatch.setattr(las2.StereoMatcher, "predict", recording_predict)
    args = ["--model", "las2-s", "--weights", "random", "--device", "cpu", "--save", save]
    assert (
        main(["predict", str(tmp_path / "left.png"), str(tmp_path / "right.png"), "-o", str(tmp_path / "o"), *args])
        == 0
    )
    assert seen == [asked]
    assert (tmp_path / "o" / "left_conf.png").exists() == asked


def _bad_inputs(tmp: Path) -> dict[str, tuple[list[str], str]]:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)
    Image.fromarray(img).save(tmp / "a.png")
    Image.fromarray(img[:, :80]).save(tmp / "narrow.png")
    Image.fromarray(img[:20]).save(tmp / "tiny.png")
    (tmp / "text.png").write_text("not an image")
    data = (tmp / "a.png").read_bytes()
    (tmp / "cut.png").write_bytes(data[: len(data) // 3])
    np.save(tmp / "two.npy", img[..., :2])
    a = str(tmp / "a.png")
    return {
        "sizes differ": ([a, str(tmp / "narrow.png")], "differ in size"),
        "under 32 px": ([str(tmp / "tiny.png"), str(tmp / "tiny.png")], "at least 32"),
        "not an image": ([str(tmp / "text.png"), a], "not an image"),
        "truncated": ([str(tmp / "cut.png"), a], "truncated"),
        "missing": ([str(tmp / "missing.png"), a], "no such file"),
        "channels": ([str(tmp / "two.npy"), str(tmp / "two.npy")], "unexpected image shape"),
        "ply without intrinsics": ([a, a, "--save", "ply"], "intrinsics"),
        "unknown save kind": ([a, a, "--save", "tiff"], "unknown --save"),
    }


@pytest.mark.parametrize(
    "case",
    [
        "sizes differ",
        "under 32 px",
        "not an image",
        "truncated",
        "missing",
        "channels",
        "ply without intrinsics",
        "unknown save kind",
    ],
)
def test_bad_input_gives_one_line_exit_2_and_no_output(case: str, tmp_path: Path, capsys) -> None:
    args, message = _bad_inputs(tmp_path)[case]
    out = tmp_path / "out"
    rc = main(["predict", *args, "-o", str(out), "--model", "las2-s", "--weights", "random", "--device", "cpu"])
    captured = capsys.readouterr()
    assert rc == 2
    error_lines = [line for line in captured.err.splitlines() if line.startswith("las2: error:")]
    assert len(error_lines) == 1 and message in error_lines[0]
    assert "Traceback" not in captured.err
    assert not out.exists() or not any(out.iterdir())


def test_console_script_bad_input_has_no_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "las2.cli", "predict", str(tmp_path / "x.png"), str(tmp_path / "y.png")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("las2: error: no such file")
    assert "Traceback" not in proc.stderr


def test_help_of_every_command() -> None:
    from las2.cli import COMMANDS, build_parser

    parser = build_parser()
    for name in COMMANDS:
        with pytest.raises(SystemExit) as info:
            parser.parse_args([name.replace("_", "-"), "--help"])
        assert info.value.code == 0


def test_demo_runs_offline(tmp_path: Path, capsys) -> None:
    rc = main(["demo", "-o", str(tmp_path), "--model", "las2-s", "--device", "cpu"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "weights:" in out and "EPE:" in out and "bad-2.0:" in out
    epe = float(out.split("EPE:")[1].split()[0])
    assert np.isfinite(epe) and epe > 0
    assert (tmp_path / "motorcycle_disp.pfm").is_file()
    from las2.models.pretrained import default_weights

    if default_weights("las2-s") is not None:  # the shipped weights, not random ones, and they work
        assert "shipped default weights" in out and "untrained" not in out
        assert epe < 2.2


def test_help_lists_the_registered_models(monkeypatch, capsys) -> None:
    """The model options' help is filled from the registry when printed: a model registered later is listed."""
    import dataclasses

    import las2.models.records as records
    from las2.cli import build_parser

    monkeypatch.setattr(records, "_RECORDS", dict(records._RECORDS))
    base = records.get_record("las2-m")
    records.register(dataclasses.replace(base, name="las2-x", aliases=(), shipped_file=None))
    for command in ("predict", "export", "bench", "pseudo-label"):
        with pytest.raises(SystemExit):
            build_parser().parse_args([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "las2-x" in text and "las2-s" in text and "las2-h" in text, command
        assert ("sgbm" in text) == (command != "export"), command
