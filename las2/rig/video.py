"""Video in, disparity video out.

- :class:`StereoFrames` iterates over (left, right) RGB uint8 frames of two videos, or of one side-by-side video
  (:func:`split_side_by_side`).
- :class:`VideoWriter` writes RGB frames (``.mp4`` MPEG-4 Part 2, ``.avi`` MJPEG, ``.mkv`` lossless FFV1).
- :func:`predict_video` runs a matcher over the frames with decoding (and rectification) in one background thread
  and colouring + encoding in another, both behind bounded queues, so that they overlap with inference instead of
  adding to it.

Decoding and encoding use OpenCV's bundled FFmpeg (``pip install 'las2[video]'``, opencv-python-headless); OpenCV
is imported on first use.
"""

from __future__ import annotations

import math
import os
import queue
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from las2.errors import InputError
from las2.eval.visualize import colour_range
from las2.inference.pipeline import put_unless_stopped

__all__ = [
    "StereoFrames",
    "VideoInfo",
    "VideoStats",
    "VideoWriter",
    "predict_video",
    "prefetch",
    "read_frames",
    "split_side_by_side",
    "video_support",
]

FOURCC = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "FFV1"}
_END = object()


def require_video() -> Any:
    """OpenCV with a video backend, or :class:`InputError` naming the ``las2[video]`` extra."""
    try:
        import cv2
    except ImportError:  # pragma: no cover - depends on the environment
        raise InputError(
            "video input needs OpenCV with FFmpeg: install las2[video] (pip install 'las2[video]')"
        ) from None
    return cv2


def video_support() -> str | None:
    """None when OpenCV can read and write video files here, else the reason it cannot."""
    try:
        import cv2
    except ImportError:
        return "OpenCV is not installed (pip install 'las2[video]')"
    try:
        if not cv2.videoio_registry.hasBackend(cv2.CAP_FFMPEG):
            return "this OpenCV build has no FFmpeg video backend"
    except AttributeError:  # pragma: no cover - very old OpenCV
        pass
    return None


def split_side_by_side(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A side-by-side frame H×2W(×C) → (left half, right half), each H×W(×C).

    Convention (ZED and most stereo cameras): the two halves are full views at half the frame width, the left
    half is the left camera. A "half-SBS" 3-D film squeezes each view horizontally; its halves are split the same
    way, so disparities come out in half-width pixels.
    """
    a = np.asarray(frame)
    width = a.shape[1]
    if width % 2:
        raise InputError(f"a side-by-side frame must have an even width, got {width} px")
    half = width // 2
    return a[:, :half], a[:, half:]


@dataclass(frozen=True)
class VideoInfo:
    """A video file's frame size (px), frame rate (frames/s; 0 when unknown) and frame count (0 when unknown)."""

    path: str
    width: int
    height: int
    fps: float
    frames: int


def _open(cv2: Any, path: str | Path) -> Any:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"no such video: {p}")
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        reason = video_support()
        raise InputError(
            f"cannot open video {p}" + (f": {reason}" if reason else " (not a video, or an unknown codec)")
        )
    return cap


def probe(path: str | Path) -> VideoInfo:
    """Size, frame rate and frame count of a video file."""
    cv2 = require_video()
    cap = _open(cv2, path)
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        return VideoInfo(
            str(path),
            int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            fps if math.isfinite(fps) else 0.0,
            max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0), 0),
        )
    finally:
        cap.release()


def read_frames(path: str | Path, max_frames: int | None = None) -> Iterator[np.ndarray]:
    """Decode a video: RGB uint8 H×W×3 frames in order."""
    cv2 = require_video()
    cap = _open(cv2, path)
    try:
        count = 0
        while max_frames is None or count < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            count += 1
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


class StereoFrames:
    """(left, right) RGB uint8 frames from two synchronised videos, or one side-by-side video.

    >>> for left, right in StereoFrames("left.mp4", "right.mp4"):
    ...     disparity = matcher.predict(left, right).disparity

    Args:
        left: left video, or the side-by-side video when ``sbs``.
        right: right video (None with ``sbs``).
        sbs: split each frame of ``left`` into halves (:func:`split_side_by_side`).
        max_frames: stop after this many pairs.

    Two videos of different length stop at the shorter one, with a warning.
    """

    def __init__(
        self, left: str | Path, right: str | Path | None = None, sbs: bool = False, max_frames: int | None = None
    ) -> None:
        if sbs == (right is not None):
            raise InputError("give two videos (LEFT RIGHT), or one side-by-side video with sbs=True / --sbs")
        self.left, self.right, self.sbs, self.max_frames = Path(left), right and Path(right), sbs, max_frames
        self.info = probe(self.left)
        self._right_frames = 0  # frames the right video's container reports (0: unknown or --sbs)
        if sbs:
            if self.info.width % 2:
                raise InputError(f"{left}: a side-by-side video must have an even width, got {self.info.width} px")
            self.size = (self.info.width // 2, self.info.height)
        else:
            other = probe(self.right)
            self._right_frames = other.frames
            if (other.width, other.height) != (self.info.width, self.info.height):
                raise InputError(
                    f"the videos differ in size: {self.info.width}×{self.info.height} vs {other.width}×{other.height}"
                )
            if self.info.frames and other.frames and self.info.frames != other.frames:
                warnings.warn(
                    f"{left} has {self.info.frames} frames and {right} {other.frames}; stopping at the shorter",
                    stacklevel=2,
                )
            self.size = (self.info.width, self.info.height)

    @property
    def fps(self) -> float:
        """Frame rate of the (left) video, frames/s (0 when the container does not say)."""
        return self.info.fps

    def __len__(self) -> int:
        """Number of pairs as far as the container tells (0 when unknown)."""
        n = self.info.frames
        if not self.sbs:
            other = self._right_frames
            n = min(n, other) if n and other else 0
        return min(n, self.max_frames) if self.max_frames is not None and n else (self.max_frames or n)

    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        if self.sbs:
            for frame in read_frames(self.left, self.max_frames):
                yield split_side_by_side(frame)
            return
        assert self.right is not None
        # the shorter video ends the iteration (warned about in __init__)
        yield from zip(read_frames(self.left, self.max_frames), read_frames(self.right, self.max_frames), strict=False)


class VideoWriter:
    """Write RGB uint8 frames to a video file; the codec follows the suffix (see :data:`FOURCC`).

    The file is written under a temporary name and moved into place by :meth:`close`, so a failed run leaves no
    partial video. The frame size is taken from the first frame.
    """

    def __init__(self, path: str | Path, fps: float, fourcc: str | None = None) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if fourcc is None and suffix not in FOURCC:
            raise InputError(f"unknown video suffix {suffix or '(none)'}; use one of {', '.join(FOURCC)}")
        self.fourcc = fourcc or FOURCC[suffix]
        self.fps = float(fps) if fps and fps > 0 else 30.0
        self._tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        self._writer: Any = None
        self._size: tuple[int, int] | None = None
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        frame = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[..., ::-1])  # RGB -> BGR
        h, w = frame.shape[:2]
        if self._writer is None:
            cv2 = require_video()
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*self.fourcc), self.fps, (w, h))
            if not self._writer.isOpened():
                self._writer = None
                raise InputError(f"cannot write {self.path} with codec {self.fourcc!r} (OpenCV without FFmpeg?)")
            self._size = (w, h)
        elif (w, h) != self._size:
            raise InputError(f"frame {self.frames} is {w}×{h}, the video is {self._size[0]}×{self._size[1]}")
        self._writer.write(frame)
        self.frames += 1

    def close(self, keep: bool = True) -> None:
        """Finish the file and move it into place (``keep``), or delete it."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._tmp.exists():
            if keep and self.frames:
                os.replace(self._tmp, self.path)
            else:
                self._tmp.unlink()

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        self.close(keep=exc_type is None)


def prefetch(items: Iterable[Any], depth: int = 4) -> Iterator[Any]:
    """Produce ``items`` in a background thread, at most ``depth`` ahead of the consumer.

    Errors raised while producing are re-raised in the consumer; closing the iterator early stops the producer.
    """
    slots: queue.Queue[Any] = queue.Queue(maxsize=max(int(depth), 1))
    stop = threading.Event()

    def put(item: Any) -> bool:
        return put_unless_stopped(slots, item, stop)

    def produce() -> None:
        try:
            for item in items:
                if not put((True, item)):
                    return
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            put((False, exc))
            return
        put((True, _END))

    thread = threading.Thread(target=produce, name="las2-decode", daemon=True)
    thread.start()
    try:
        while True:
            ok, item = slots.get()
            if not ok:
                raise item
            if item is _END:
                return
            yield item
    finally:
        stop.set()
        thread.join(timeout=5.0)


class BackgroundSink:
    """Apply ``consume`` to submitted items in a background thread, with at most ``depth`` items waiting.

    :meth:`submit` blocks when the queue is full (back-pressure) and re-raises an earlier error of ``consume``;
    :meth:`close` waits for the queue to drain and re-raises too.
    """

    def __init__(self, consume: Callable[[Any], None], depth: int = 4) -> None:
        self._consume = consume
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=max(int(depth), 1))
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="las2-encode", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _END:
                return
            if self._error is None:
                try:
                    self._consume(item)
                except BaseException as exc:  # noqa: BLE001 - re-raised in the submitting thread
                    self._error = exc

    def submit(self, item: Any) -> None:
        if self._error is not None:
            raise self._error
        self._queue.put(item)

    def close(self) -> None:
        self._queue.put(_END)
        self._thread.join()
        if self._error is not None:
            raise self._error


@dataclass
class VideoStats:
    """Frames written, wall time of the whole pipeline and of inference alone (seconds), colour range (px)."""

    frames: int
    seconds: float
    inference_seconds: float
    vmin: float
    vmax: float

    @property
    def fps(self) -> float:
        """Pairs per second of the whole pipeline (decode, inference, encode overlapped)."""
        return self.frames / self.seconds if self.seconds > 0 else float("nan")

    @property
    def inference_fps(self) -> float:
        """Pairs per second of inference alone."""
        return self.frames / self.inference_seconds if self.inference_seconds > 0 else float("nan")


def predict_video(
    matcher: Any,
    frames: Iterable[tuple[np.ndarray, np.ndarray]],
    output: str | Path | None,
    fps: float = 30.0,
    vmin: float | None = None,
    vmax: float | None = None,
    per_frame_range: bool = False,
    transform: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
    on_frame: Callable[[int, np.ndarray, Any], None] | None = None,
    postprocess: Callable[[np.ndarray], np.ndarray] | None = None,
    depth: int = 4,
    progress: Callable[[int], None] | None = None,
) -> VideoStats:
    """Disparity for every frame pair, written as a colour (turbo) video.

    Decoding (+ ``transform``, e.g. :meth:`las2.rig.StereoRectifier.rectify`) runs in one background thread and
    colouring + encoding (+ ``on_frame``) in another, each behind a queue of ``depth`` items; inference runs in
    the calling thread.

    Args:
        matcher: anything with ``predict(left, right)`` returning an object with ``.disparity`` (float32 H×W px),
            e.g. :class:`las2.StereoMatcher`.
        frames: (left, right) RGB frames, e.g. :class:`StereoFrames`.
        output: the colour video (suffix picks the codec), or None for no video.
        fps: frame rate written into the video.
        vmin, vmax: colour range in px. By default fixed for the whole video from the first frame
            (:func:`las2.outputs.colour_range`: 1st–99th percentile of the valid disparities, plus a margin), so
            colours do not flicker; ``per_frame_range`` applies that rule to every frame instead.
        on_frame: called as ``on_frame(index, disparity, prediction)`` in the encoding thread, with the
            post-processed disparity (e.g. to save PFM/NPY).
        postprocess: applied to each disparity before colouring and ``on_frame`` (e.g. un-rectification).
        progress: called with 1 after each frame (e.g. ``tqdm.update``).
    Returns:
        :class:`VideoStats`.
    """
    from las2.eval.visualize import colorize

    writer = VideoWriter(output, fps) if output is not None else None
    fixed: list[tuple[float, float]] = []

    def frame_range(disparity: np.ndarray) -> tuple[float | None, float | None]:
        if per_frame_range:
            return vmin, vmax  # None: that frame's own colour_range
        if not fixed:
            fixed.append(colour_range(disparity, vmin=vmin, vmax=vmax))
        return fixed[0]

    def encode(item: tuple[int, Any]) -> None:
        index, prediction = item
        disparity = prediction.disparity
        if postprocess is not None:
            disparity = postprocess(disparity)
        if writer is not None:
            writer.write(colorize(disparity, *frame_range(disparity)))
        if on_frame is not None:
            on_frame(index, disparity, prediction)

    source: Iterable[Any] = frames
    if transform is not None:
        source = (transform(l, r) for l, r in frames)
    start = time.perf_counter()
    infer = 0.0
    count = 0
    sink = BackgroundSink(encode, depth)
    ok = False
    try:
        for left, right in prefetch(source, depth):
            t0 = time.perf_counter()
            prediction = matcher.predict(left, right)
            infer += time.perf_counter() - t0
            sink.submit((count, prediction))
            count += 1
            if progress is not None:
                progress(1)
        sink.close()
        ok = True
    finally:
        if not ok:
            try:
                sink.close()
            except BaseException:  # noqa: BLE001 - the first error is the one reported
                pass
        if writer is not None:
            writer.close(keep=ok)
    if count == 0:
        raise InputError("the video has no frames")
    seconds = time.perf_counter() - start
    lo, hi = fixed[0] if fixed else (float("nan"), float("nan"))
    return VideoStats(count, seconds, infer, lo, hi)
