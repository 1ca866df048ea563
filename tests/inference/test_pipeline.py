"""las2.inference.pipeline (reader / inference / writer threads) and StereoMatcher.predict from several threads."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

import las2
from las2.errors import InputError
from las2.inference.pipeline import run_pipeline


def test_pipeline_keeps_order_overlaps_stages_and_bounds_memory():
    active = {"read": 0, "infer": 0, "write": 0}
    overlap = []
    in_flight = [0]
    peak = [0]
    lock = threading.Lock()

    def stage(name, value):
        with lock:
            active[name] += 1
            overlap.append(sum(1 for v in active.values() if v))
        time.sleep(0.01)
        with lock:
            active[name] -= 1
        return value

    def read(job):
        with lock:
            in_flight[0] += 1
            peak[0] = max(peak[0], in_flight[0])
        return stage("read", job * 10)

    written = []

    def write(job, decoded, result):
        stage("write", None)
        written.append((job, decoded, result))
        with lock:
            in_flight[0] -= 1

    count = run_pipeline(range(40), read, lambda d: stage("infer", d + 1), write, queue_size=2)
    assert count == 40
    assert written == [(j, j * 10, j * 10 + 1) for j in range(40)]  # input order, every job once
    assert max(overlap) >= 2  # stages really ran at the same time
    assert peak[0] <= 2 * 2 + 3  # bounded: 2 queues of 2 + one item in each stage


def test_pipeline_reraises_the_first_error_and_writes_what_was_inferred():
    written = []

    def read(job):
        if job == 5:
            raise InputError("pair 5 is broken")
        return job

    with pytest.raises(InputError, match="pair 5"):
        run_pipeline(range(100), read, lambda d: d, lambda j, d, r: written.append(j), queue_size=1)
    assert written == [0, 1, 2, 3, 4]

    def bad_write(job, decoded, result):
        if job == 2:
            raise OSError("disk full")
        written.append(job)

    with pytest.raises(OSError, match="disk full"):
        run_pipeline(range(1000), lambda j: j, lambda d: d, bad_write)
    with pytest.raises(ZeroDivisionError):
        run_pipeline(range(10), lambda j: j, lambda d: 1 // (d - 3), lambda j, d, r: None)
    assert threading.active_count() < 10  # no thread left behind


def test_stereo_matcher_predict_from_two_threads_matches_sequential(shared_dir: Path):
    weights = shared_dir / "reference" / "las2" / "las2_h_random.safetensors"
    if not weights.is_file():
        pytest.skip(f"reference LAS2-H weights missing at {weights}")
    # the fast LAS2-H pass keeps per-pass buffers: without the matcher's lock, two threads would mix them
    matcher = las2.StereoMatcher("las2-h", weights=weights, optimize=True, iters=2)
    rng = np.random.default_rng(0)
    pairs = []
    for shift in (2, 5, 9):
        left = rng.integers(0, 255, (64, 128, 3), dtype=np.uint8)
        pairs.append((left, np.roll(left, -shift, axis=1)))
    expected = [matcher.predict(left, right).disparity for left, right in pairs]
    results: dict[tuple[int, int], np.ndarray] = {}
    errors = []

    def worker(tid: int) -> None:
        try:
            for i in range(len(pairs)) if tid == 0 else reversed(range(len(pairs))):
                results[(tid, i)] = matcher.predict(*pairs[i]).disparity
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(t,)) for t in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for (_, key), disparity in results.items():
        np.testing.assert_array_equal(disparity, expected[key])
    assert len(results) == 2 * len(pairs)
