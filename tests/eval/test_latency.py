import argparse
import json

import pytest
import torch
from torch import nn

from las2.commands import bench
from las2.errors import InputError
from las2.eval.latency import measure_latency, measure_latency_subprocess, parse_size


class TinyStereo(nn.Module):
    """Stands in for a LAS2 model: model(left, right, test_mode=True) -> B×1×H×W."""

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(6, 1, 3, padding=1)
        self.calls = 0

    def forward(self, left, right, test_mode=False):
        self.calls += 1
        return self.conv(torch.cat([left, right], 1) / 255.0)


def test_measure_latency_tiny_module_cpu():
    net = TinyStereo()
    r = measure_latency(net, 32, 64, device="cpu", warmup=2, runs=5, threads=1)
    assert net.calls == 7
    assert r["model"] == "TinyStereo" and r["params"] == 6 * 9 + 1
    assert (r["height"], r["width"], r["batch"]) == (32, 64, 1)
    assert r["device"] == "cpu" and r["timing"] == "perf_counter" and r["threads"] == 1
    assert len(r["times_ms"]) == 5
    lat = r["latency_ms"]
    assert 0 < lat["min"] <= lat["median"] <= lat["max"] and lat["min"] <= lat["p90"] <= lat["max"]
    assert r["fps"] == pytest.approx(1000.0 / lat["median"])
    assert r["peak_rss_mb"] > 0 and r["amp"] == "none" and r["compile"] is False
    assert "logical cores" in r["device_name"]


def test_peak_rss_sees_a_large_allocation():
    class Hungry(TinyStereo):
        def forward(self, left, right, test_mode=False):
            big = torch.ones(512 * 2**20 // 4)  # 512 MiB, touched: more than any freed heap a test run leaves
            return super().forward(left, right) + big[0]

    r = measure_latency(Hungry(), 32, 32, warmup=0, runs=1)
    assert r["peak_rss_delta_mb"] > 400
    assert r["peak_rss_mb"] >= r["rss_before_mb"] + 400


def test_cpu_bf16_autocast_runs():
    r = measure_latency(TinyStereo(), 32, 32, warmup=0, runs=1, amp_dtype="bf16")
    assert r["amp"] == "bf16"


def test_bad_arguments():
    with pytest.raises(InputError, match="multiple of 32"):
        measure_latency(TinyStereo(), 30, 64, warmup=0, runs=1)
    with pytest.raises(InputError):
        measure_latency(TinyStereo(), 32, 64, warmup=0, runs=0)
    with pytest.raises(InputError):
        measure_latency(TinyStereo(), 32, 64, amp_dtype="int8")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="CUDA"):
            measure_latency(TinyStereo(), 32, 64, device="cuda")
    assert parse_size("480x640") == (480, 640)
    with pytest.raises(InputError):
        parse_size("480")


def test_sgbm_latency():
    pytest.importorskip("cv2")
    r = measure_latency("sgbm", 48, 256, warmup=0, runs=2, threads=1)
    assert r["model"] == "sgbm" and r["runs"] == 2 and r["latency_ms"]["median"] > 0


def _bench_args(**kw):
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    argv = []
    for key, value in kw.items():
        flag = "--" + key.replace("_", "-")
        argv += [flag] + (value if isinstance(value, list) else [str(value)])
    return parser.parse_args(argv)


def test_bench_command_two_models_json(tmp_path, capsys):
    pytest.importorskip("cv2")
    out = tmp_path / "bench.json"
    args = _bench_args(model=["sgbm", "las2-s"], size="64x128", device="cpu", warmup=0, runs=1, json=out)
    assert bench.run(args) == 0
    doc = json.loads(out.read_text())
    assert doc["kind"] == "bench"
    assert [r["model"] for r in doc["results"]] == ["sgbm", "las2-s"]
    assert all(r["isolated"] for r in doc["results"])
    text = capsys.readouterr().out
    assert "| sgbm | 64x128 | cpu |" in text and "| las2-s | 64x128 | cpu |" in text


def test_subprocess_measurement_and_error_propagation():
    pytest.importorskip("cv2")
    r = measure_latency_subprocess("sgbm", height=32, width=64, warmup=0, runs=1)
    assert r["isolated"] is True and r["model"] == "sgbm" and r["runs"] == 1
    with pytest.raises(InputError, match="unknown model"):
        measure_latency_subprocess("las2-x", height=32, width=64, warmup=0, runs=1)


def test_bench_command_in_process(tmp_path):
    out = tmp_path / "b.json"
    args = _bench_args(model=["las2-s"], size="64x64", device="cpu", warmup=0, runs=1, json=out)
    args.no_isolate = True
    assert bench.run(args) == 0
    (r,) = json.loads(out.read_text())["results"]
    assert r["isolated"] is False
    assert r["model"] == "las2-s" and r["params"] > 1_000_000


def test_bench_command_rejects_bad_size():
    with pytest.raises(InputError):
        bench.run(_bench_args(model=["las2-s"], size="100x100", device="cpu", warmup=0, runs=1))


def test_optimized_fast_path_is_timed() -> None:
    from las2.eval.latency import measure_latency

    result = measure_latency("las2-s", 64, 192, "cpu", warmup=0, runs=1, optimize=True)
    assert result["optimize"] is True and result["latency_ms"]["median"] > 0


def test_compiled_fast_path_drops_the_gemm_blocks(monkeypatch) -> None:
    """--optimize --compile compiles the fast path without GEMM blocks (the compiler fuses plain blocks better)."""
    from las2.deploy.blocks import GemmFasterNetBlock
    from las2.eval.latency import measure_latency
    from las2.models.layers import FasterNetBlock

    compiled = []

    def fake_compile(net, *args, **kwargs):  # record what would be compiled, run it eagerly
        compiled.append(net)
        return net

    monkeypatch.setattr(torch, "compile", fake_compile)
    measure_latency("las2-s", 64, 192, "cpu", warmup=0, runs=1, optimize=True, compile=False)
    assert compiled == []
    measure_latency("las2-s", 64, 192, "cpu", warmup=0, runs=1, optimize=True, compile=True)
    nets = [c for c in compiled if isinstance(c, torch.nn.Module)]  # the forward (and infer) of one copy
    assert nets and all(n is nets[0] for n in nets)
    assert not any(isinstance(m, GemmFasterNetBlock) for m in nets[0].modules())
    assert any(isinstance(m, FasterNetBlock) for m in nets[0].modules())
