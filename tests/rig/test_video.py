"""Video in / disparity video out: reader, writer, side-by-side split, the threaded pipeline and the CLI."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from rig_helpers import assert_one_line_errors

from las2.cli import main
from las2.errors import InputError
from las2.rig.video import (
    BackgroundSink,
    StereoFrames,
    VideoWriter,
    colour_range,
    prefetch,
    read_frames,
    split_side_by_side,
    video_support,
)

_reason = video_support()
needs_video = pytest.mark.skipif(_reason is not None, reason=f"no video support: {_reason}")


def _clip(n: int = 4, h: int = 64, w: int = 96) -> list[tuple[np.ndarray, np.ndarray]]:
    """A short panning stereo clip with a known 6 px disparity (right = left shifted)."""
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (h, w + 8 * n + 6, 3), dtype=np.uint8)
    texture = np.repeat(np.repeat(texture[::2, ::2], 2, 0), 2, 1)[:h]
    return [(texture[:, 6 + 8 * i : 6 + 8 * i + w], texture[:, 8 * i : 8 * i + w]) for i in range(n)]


def _write(path: Path, frames: list[np.ndarray], fps: float = 12.0) -> None:
    with VideoWriter(path, fps) as writer:
        for f in frames:
            writer.write(f)


@needs_video
def test_lossless_round_trip_and_probe(tmp_path: Path) -> None:
    frames = [l for l, _ in _clip()]
    _write(tmp_path / "a.mkv", frames)
    back = list(read_frames(tmp_path / "a.mkv"))
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        np.testing.assert_array_equal(a, b)  # FFV1 is lossless, RGB order kept
    _write(tmp_path / "a.mp4", frames)
    lossy = list(read_frames(tmp_path / "a.mp4"))
    assert len(lossy) == len(frames) and lossy[0].shape == frames[0].shape
    assert not list(tmp_path.glob(".*partial*"))


def test_side_by_side_split() -> None:
    frame = np.arange(4 * 10 * 3).reshape(4, 10, 3)
    left, right = split_side_by_side(frame)
    np.testing.assert_array_equal(left, frame[:, :5])
    np.testing.assert_array_equal(right, frame[:, 5:])
    with pytest.raises(InputError, match="even width"):
        split_side_by_side(frame[:, :9])


def test_prefetch_overlaps_and_propagates_errors() -> None:
    produced = []

    def items():
        for i in range(5):
            produced.append((i, threading.current_thread().name))
            yield i

    assert list(prefetch(items(), depth=2)) == list(range(5))
    assert all(name == "las2-decode" for _, name in produced)

    def broken():
        yield 1
        raise OSError("decoder died")

    with pytest.raises(OSError, match="decoder died"):
        list(prefetch(broken()))
    seen = []
    sink = BackgroundSink(lambda x: seen.append((x, threading.current_thread().name)), depth=1)
    for i in range(3):
        sink.submit(i)
    sink.close()
    assert [x for x, _ in seen] == [0, 1, 2] and {n for _, n in seen} == {"las2-encode"}
    failing = BackgroundSink(lambda x: 1 / 0)
    failing.submit(1)
    with pytest.raises(ZeroDivisionError):
        failing.close()


@needs_video
@pytest.mark.slow
def test_predict_video_two_files_and_sbs(tmp_path: Path, capsys) -> None:
    from las2.inference.api import StereoMatcher
    from las2.outputs import colorize

    clip = _clip(3)
    _write(tmp_path / "left.mkv", [l for l, _ in clip])
    _write(tmp_path / "right.mkv", [r for _, r in clip])
    _write(tmp_path / "sbs.mkv", [np.concatenate(p, axis=1) for p in clip])
    model = ["--model", "las2-s", "--device", "cpu"]  # shipped weights: the same model in the CLI and below
    out = tmp_path / "out"
    rc = main(
        [
            "predict",
            "--video",
            str(tmp_path / "left.mkv"),
            str(tmp_path / "right.mkv"),
            "-o",
            str(out),
            "--frames",
            "npy",
            "--video-out",
            str(out / "disp.mkv"),
            *model,
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    assert "pairs/s" in err and "3 frame pairs" in err
    matcher = StereoMatcher("las2-s", device="cpu")
    decoded = list(StereoFrames(tmp_path / "left.mkv", tmp_path / "right.mkv"))
    disparities = [np.load(out / f"left_{i:06d}_disp.npy") for i in range(3)]
    for i in (0, 2):
        np.testing.assert_allclose(disparities[i], matcher.predict(*decoded[i]).disparity, atol=1e-4)
    video = list(read_frames(out / "disp.mkv"))
    lo, hi = colour_range(disparities[0])  # one range for every frame: no flicker
    assert len(video) == 3
    for frame, d in zip(video, disparities, strict=True):
        np.testing.assert_array_equal(frame, colorize(d, lo, hi))
    rc = main(
        [
            "predict",
            "--video",
            "--sbs",
            str(tmp_path / "sbs.mkv"),
            "-o",
            str(tmp_path / "sbs_out"),
            "--frames",
            "npy",
            *model,
        ]
    )
    assert rc == 0 and (tmp_path / "sbs_out" / "sbs_disp.mp4").is_file()
    for i in range(3):
        np.testing.assert_allclose(np.load(tmp_path / "sbs_out" / f"sbs_{i:06d}_disp.npy"), disparities[i], atol=1e-4)


@needs_video
def test_video_errors(tmp_path: Path, capsys) -> None:
    _write(tmp_path / "one.mkv", [np.zeros((64, 96, 3), np.uint8)] * 2)
    (tmp_path / "text.mp4").write_text("not a video")
    cases = [
        (["--video", str(tmp_path / "missing.mp4"), str(tmp_path / "missing.mp4")], "no such video"),
        (["--video", str(tmp_path / "text.mp4"), str(tmp_path / "text.mp4")], "cannot open video"),
        (["--video", str(tmp_path / "one.mkv")], "needs LEFT and RIGHT"),
        (["--video", "--sbs", str(tmp_path / "one.mkv"), str(tmp_path / "one.mkv")], "not LEFT and RIGHT"),
        ([str(tmp_path / "one.mkv"), "--frames", "npy"], "need --video"),
        (["--video", str(tmp_path / "one.mkv"), str(tmp_path / "one.mkv"), "--frames", "ply"], "unknown --frames"),
    ]
    assert_one_line_errors(main, cases, tmp_path / "out", capsys)
