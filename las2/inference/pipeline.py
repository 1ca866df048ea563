"""Many pairs through one matcher: decoding and writing overlap with inference, in bounded memory.

:func:`run_pipeline` runs three stages at once: a reader thread decodes pair *k + 1* (image decoding releases
the GIL) while the calling thread runs inference on pair *k* and a writer thread encodes and writes pair *k − 1*.
The queues between the stages hold at most ``queue_size`` items each, so at most ``2 · queue_size + 3`` pairs
are in memory whatever the number of pairs. Items come out in input order. The first exception raised by any
stage stops the reader, lets the writer finish what inference already produced, and is re-raised in the
calling thread (``las2 predict`` turns a :class:`las2.errors.Las2Error` into its one-line error).

>>> run_pipeline(jobs, read=decode_pair, infer=lambda pair: matcher.predict(*pair), write=save)
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any

_DONE = object()


class _Failure:
    """An exception carried through a queue to the stage that re-raises it."""

    def __init__(self, error: BaseException) -> None:
        self.error = error


def put_unless_stopped(q: queue.Queue[Any], item: Any, stop: threading.Event, poll_s: float = 0.1) -> bool:
    """Block until ``item`` is queued (True) or ``stop`` is set (False), polling every ``poll_s`` seconds."""
    while not stop.is_set():
        try:
            q.put(item, timeout=poll_s)
            return True
        except queue.Full:
            continue
    return False


def run_pipeline(
    jobs: Sequence[Any] | Iterable[Any],
    read: Callable[[Any], Any],
    infer: Callable[[Any], Any],
    write: Callable[[Any, Any, Any], None],
    queue_size: int = 2,
    progress: Callable[[], None] | None = None,
) -> int:
    """Run ``write(job, read(job), infer(read(job)))`` for every job, the three stages overlapping.

    Args:
        jobs: work items in order (e.g. ``(left_path, right_path, name)`` tuples).
        read: job → decoded input (runs in the reader thread).
        infer: decoded input → result (runs in the calling thread: the thread that owns the model).
        write: (job, decoded input, result) → None (runs in the writer thread, in job order).
        queue_size: bound of each of the two queues (≥ 1).
        progress: called in the writer thread after each job is written.
    Returns:
        The number of jobs written.
    Raises:
        The first exception of any stage (later jobs are not read; jobs already inferred are written).
    """
    if queue_size < 1:
        raise ValueError(f"queue_size must be at least 1, got {queue_size}")
    to_infer: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
    to_write: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
    stop = threading.Event()
    written = [0]
    write_error: list[BaseException] = []

    def put(q: queue.Queue[Any], item: Any) -> bool:
        return put_unless_stopped(q, item, stop)

    def reader() -> None:
        try:
            for job in jobs:
                if stop.is_set() or not put(to_infer, (job, read(job))):
                    return
        except BaseException as exc:  # carried to the calling thread
            put(to_infer, _Failure(exc))
            return
        put(to_infer, _DONE)

    def writer() -> None:
        while True:
            item = to_write.get()
            if item is _DONE:
                return
            job, decoded, result = item
            try:
                write(job, decoded, result)
            except BaseException as exc:
                write_error.append(exc)
                stop.set()
                return
            written[0] += 1
            if progress is not None:
                progress()

    read_thread = threading.Thread(target=reader, name="las2-reader", daemon=True)
    write_thread = threading.Thread(target=writer, name="las2-writer", daemon=True)
    read_thread.start()
    write_thread.start()
    failure: BaseException | None = None
    try:
        while not stop.is_set():
            try:
                item = to_infer.get(timeout=0.1)
            except queue.Empty:
                continue
            if item is _DONE:
                break
            if isinstance(item, _Failure):
                failure = item.error
                break
            job, decoded = item
            result = infer(decoded)
            while write_thread.is_alive() and not stop.is_set():
                try:
                    to_write.put((job, decoded, result), timeout=0.1)
                    break
                except queue.Full:
                    continue
            del item, decoded, result
    except BaseException as exc:
        failure = exc
    finally:
        stop_reading = failure is not None or stop.is_set()
        if stop_reading:
            stop.set()
        # let the writer drain what inference produced, then end it
        while write_thread.is_alive():
            try:
                to_write.put(_DONE, timeout=0.1)
                break
            except queue.Full:
                continue
        write_thread.join()
        stop.set()
        read_thread.join()
    if write_error:
        raise write_error[0]
    if failure is not None:
        raise failure
    return written[0]
