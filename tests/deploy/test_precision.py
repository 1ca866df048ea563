"""bf16 autocast on the CPU (the CI stand-in for the GPU mixed-precision path) and run-time helpers.

Tolerance (documented in docs/deployment.md): on the LAS2-S reference pair with the reference random weights,
bf16 autocast differs from fp32 by ≈0.07 px on average and ≈1 px at worst; the test allows mean ≤ 0.5 px and
max ≤ 8 px (disparities there average 89 px), and requires finite float32 outputs and confidence in [0, 1].
"""

from __future__ import annotations

import os

import pytest
import torch

from las2.deploy.runtime import autocast, set_threads
from las2.errors import InputError


def test_bf16_autocast_on_cpu_close_to_fp32(reference_s):
    model, vectors = reference_s
    left = vectors["left"][..., :128, :256].float()
    right = vectors["right"][..., :128, :256].float()
    with torch.inference_mode():
        ref = model(left, right, test_mode=True)
        with autocast("cpu", "bf16"):
            disp, conf = model.infer(left, right)
    disp, conf = disp.float(), conf.float()
    assert torch.isfinite(disp).all() and torch.isfinite(conf).all()
    diff = (disp - ref).abs()
    assert diff.mean().item() <= 0.5
    assert diff.max().item() <= 8.0
    assert 0.0 <= conf.min().item() and conf.max().item() <= 1.0


def test_autocast_rejects_fp16_on_cpu_and_unknown_dtypes():
    with pytest.raises(InputError, match="bf16"):
        autocast("cpu", "fp16")
    with pytest.raises(InputError, match="amp"):
        autocast("cuda", "int8")
    with autocast("cpu", None):
        assert not torch.is_autocast_enabled("cpu")


def test_set_threads_round_trip():
    current = torch.get_num_threads()
    try:
        assert set_threads(1) == 1
        assert set_threads(None) == 1
    finally:
        torch.set_num_threads(current)
    with pytest.raises(InputError):
        set_threads(0)


def _glibc() -> bool:
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        ctypes.CDLL(None).gnu_get_libc_version  # noqa: B018
    except AttributeError:
        return False
    return True


# Preamble of the fresh-interpreter probes: glibc's allocator counters and ``mapped(size)``, whether a block of
# ``size`` bytes allocated now is mapped on its own (``mallinfo2().hblkhd`` grows by it); the block is freed.
_MALLOC_PROBE = (
    "import ctypes, sys\n"
    "class Info(ctypes.Structure):\n"
    "    _fields_ = [(n, ctypes.c_size_t) for n in 'arena ordblks smblks hblks hblkhd usmblks fsmblks "
    "uordblks fordblks keepcost'.split()]\n"
    "libc = ctypes.CDLL(None); libc.malloc.restype = ctypes.c_void_p; libc.free.argtypes = [ctypes.c_void_p]\n"
    "libc.mallinfo2.restype = Info\n"
    "def mapped(size):\n"
    "    before = libc.mallinfo2().hblkhd; p = libc.malloc(size); grew = libc.mallinfo2().hblkhd - before\n"
    "    libc.free(p); return grew >= size\n"
)


def _run_probe(body: str, flag: str, extra_env: dict[str, str] | None = None) -> list[str]:
    """Run ``_MALLOC_PROBE + body`` in a fresh interpreter (``sys.argv[1] == flag``, no MALLOC_* or
    GLIBC_TUNABLES unless ``extra_env`` sets them); its printed words."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "GLIBC_TUNABLES"}
    done = subprocess.run(
        [sys.executable, "-c", _MALLOC_PROBE + body, flag],
        env={**env, **(extra_env or {})},
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.split()


@pytest.mark.skipif(not _glibc(), reason="bound_heap sets glibc allocator options; this C library is not glibc")
def test_bound_heap_sets_glibc_thresholds_unless_the_environment_does():
    """In a fresh interpreter glibc maps a 1 MB block on its own (its first mmap threshold is 128 KB); after
    ``bound_heap()`` (32 MB) the block comes from the heap (glibc's count of mapped bytes, ``mallinfo2().hblkhd``,
    does not grow). With MALLOC_* or a malloc GLIBC_TUNABLES entry in the environment ``bound_heap`` changes
    nothing."""
    body = (
        "from las2.deploy.runtime import bound_heap\n"
        "ok = bound_heap() if sys.argv[1] == '1' else None\n"
        "print(ok, mapped(1 << 20))\n"
    )
    assert _run_probe(body, "0") == ["None", "True"]  # glibc's default: mapped
    assert _run_probe(body, "1") == ["True", "False"]  # bounded: from the heap, reused by the next call
    assert _run_probe(body, "1", {"MALLOC_ARENA_MAX": "2"}) == ["False", "True"]  # the user's environment wins
    assert _run_probe(body, "1", {"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"})[0] == "False"


@pytest.mark.skipif(not _glibc(), reason="compact_heap sets glibc allocator options; this C library is not glibc")
def test_compact_heap_maps_mid_size_blocks_only_inside_and_only_when_bounded():
    """In a fresh interpreter that called ``bound_heap()``, a 3 MB block (below the 32 MB bound) is mapped on its
    own inside ``compact_heap()``, also after a nested block has ended, and comes from the heap after the outer
    block: the bound holds again. In a process that did not bound its heap, ``compact_heap`` leaves glibc's own
    (dynamic) threshold alone: raised to 16 MB by a freed block, it serves the 3 MB block from the heap inside
    too."""
    body = (
        "from las2.deploy.runtime import bound_heap, compact_heap\n"
        "if sys.argv[1] == '1':\n"
        "    bound_heap()\n"
        "else:\n"
        "    libc.free(libc.malloc(16 << 20))  # glibc raises its threshold to 16 MB\n"
        "with compact_heap():\n"
        "    with compact_heap():\n"
        "        pass\n"
        "    inside = mapped(3 << 20)  # after a nested block ended: still compact\n"
        "print(inside, mapped(3 << 20))\n"
    )
    assert _run_probe(body, "1") == ["True", "False"]
    assert _run_probe(body, "0") == ["False", "False"]


def test_stereo_matcher_bounds_the_heap_for_cpu_networks_unless_told_not_to(monkeypatch):
    """A LAS2 network on the CPU bounds the heap by default: mmap threshold 32 MB, trim threshold 128 MB for
    S/M/L and 512 MB for LAS2-H (whose iterations free more at the heap's top), and a later S keeps a higher
    bound already set; ``heap="system"`` and SGBM leave the allocator alone (and the first call is not
    compacted); an unknown policy is an input error."""
    import las2
    import las2.deploy.runtime as runtime
    from las2.errors import InputError
    from las2.inference.matchers import build_matcher

    thresholds: list[tuple[int, int]] = []
    monkeypatch.setattr(
        runtime,
        "bound_heap",
        lambda mmap_threshold, trim_threshold: not thresholds.append((mmap_threshold, trim_threshold)),
    )
    monkeypatch.setattr(runtime, "_bounded_heap", None)
    small = las2.StereoMatcher("las2-s", weights=None, device="cpu", optimize=False)
    assert small.heap_bounded and small.heap == "bounded"
    assert las2.StereoMatcher("las2-h", weights=None, device="cpu", optimize=False).heap_bounded
    assert thresholds == [(32 << 20, 128 << 20), (32 << 20, 512 << 20)]
    monkeypatch.setattr(runtime, "_bounded_heap", (None, 32 << 20, 512 << 20))  # as after H
    assert las2.StereoMatcher("las2-s", weights=None, device="cpu", optimize=False).heap_bounded
    assert thresholds[-1] == (32 << 20, 512 << 20)  # never lowered
    thresholds.clear()
    system = las2.StereoMatcher("las2-s", weights=None, device="cpu", optimize=False, heap="system")
    assert not system.heap_bounded and not getattr(build_matcher("sgbm", weights=None), "heap_bounded", False)
    assert thresholds == []
    monkeypatch.setattr(runtime, "_bounded_heap", (None, runtime.HEAP_MMAP_THRESHOLD, runtime.HEAP_TRIM_THRESHOLD))
    assert system._first_call_heap((1, 3, 32, 64)).__class__.__name__ == "nullcontext"
    assert small._first_call_heap((1, 3, 32, 64)).__class__.__name__ != "nullcontext"
    with pytest.raises(InputError, match="heap must be one of"):
        las2.StereoMatcher("las2-s", weights=None, heap="small")
    with pytest.raises(InputError, match="heap must be one of"):
        build_matcher("sgbm", weights=None, heap="small")


@pytest.mark.skipif(not _glibc(), reason="StereoMatcher bounds glibc's heap; this C library is not glibc")
def test_a_plain_python_process_gets_the_bounded_heap_from_stereo_matcher():
    """In a fresh interpreter, building ``StereoMatcher("las2-s")`` on the CPU is enough to bound the heap at
    the S/M/L thresholds, as under ``las2 predict`` on a folder (that ``bound_heap`` then takes effect in glibc
    is the test above); with ``heap="system"`` nothing is set."""
    body = (
        "import las2\n"
        "from las2.deploy.runtime import heap_bound\n"
        "matcher = las2.StereoMatcher('las2-s', weights=None, optimize=False, heap=sys.argv[1])\n"
        "print(matcher.heap_bounded, heap_bound())\n"
    )
    assert _run_probe(body, "bounded") == ["True", f"({32 << 20},", f"{128 << 20})"]
    assert _run_probe(body, "system") == ["False", "None"]
