"""The CPU-side parts of benchmarks/gpu_check.py (the GPU check itself needs a CUDA machine)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "gpu_check.py"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, check=False)


def test_compare_eval_and_report_merge(tmp_path: Path, benchmark_script):
    gpu_check = benchmark_script("gpu_check")
    cpu = {"metrics": {"epe": 1.3657, "bad2.0": 11.60}}
    assert gpu_check.compare_eval(cpu, {"metrics": {"epe": 1.3700, "bad2.0": 11.62}})["ok"] is True
    assert gpu_check.compare_eval(cpu, {"metrics": {"epe": 1.3800, "bad2.0": 11.60}})["ok"] is False
    gpu_check.write_json(tmp_path, "train", {"ok": True, "losses": [1.0]})
    gpu_check.write_json(tmp_path, "nccl", {"ok": False, "error": "no GPU"})
    proc = _run("report", "--out", str(tmp_path))
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    assert proc.returncode == 1 and report["ok"] is False  # the failed nccl step fails the report
    assert report["steps"]["train"]["losses"] == [1.0]
    assert "missing" in report["steps"]["eval"]


@pytest.mark.slow
def test_train_and_latency_steps_run_on_the_cpu(tmp_path: Path):
    args = ["--out", str(tmp_path), "--device", "cpu", "--height", "64", "--width", "128"]
    proc = _run("train", *args, "--steps", "2", "--batch", "1")
    proc.check_returncode()
    train = json.loads((tmp_path / "train.json").read_text())
    assert train["ok"] is True and len(train["losses"]) == 2 and train["amp"] == "bf16"
    args = ["latency", "--out", str(tmp_path), "--device", "cpu", "--models", "las2-s", "--amps", "none"]
    proc = _run(*args, "--height", "64", "--width", "128", "--warmup", "0", "--runs", "1")
    proc.check_returncode()
    rows = json.loads((tmp_path / "latency.json").read_text())["rows"]
    assert [(r["model"], r["amp"], r["compile"]) for r in rows] == [("las2-s", "none", False)]
    assert rows[0]["latency_ms"]["median"] > 0 and "error" not in rows[0]
    assert _run("nccl", "--out", str(tmp_path), "--device", "cpu").returncode != 0  # refuses without torchrun


@pytest.mark.slow
def test_process_group_and_eval_steps_run_on_the_cpu(tmp_path: Path, shared_dir: Path):
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "1"]
    proc = subprocess.run(
        [*torchrun, str(SCRIPT), "nccl", "--out", str(tmp_path), "--device", "cpu"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    group = json.loads((tmp_path / "nccl.json").read_text())
    assert group["ok"] is True and group["backend"] == "gloo" and group["world_size"] == 1
    proc = _run("eval", "--out", str(tmp_path), "--device", "cpu", "--limit", "1", "--data", str(shared_dir / "data"))
    assert proc.returncode == 0, proc.stdout[-2000:]
    compared = json.loads((tmp_path / "eval.json").read_text())
    assert compared["ok"] is True and compared["abs_diff_epe"] <= compared["tolerance_px"]
    assert 0 < compared["cpu"]["epe"] < 10  # a real evaluation ran, once per device
    assert (tmp_path / "eval_cpu" / "results.json").is_file()
