"""The cached ONNX graph of the shipped model: its cache entry, when ``las2 predict`` runs it, and that it then
runs without torch and gives PyTorch's disparities."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from las2.inference import graph_cache
from las2.inference.graph_cache import cache_root, find_cached_graph, quick_start_graph, store_cached_graph


@pytest.fixture
def assets(tmp_path: Path) -> Path:
    folder = tmp_path / "assets"
    folder.mkdir()
    (folder / "las2_s.safetensors").write_bytes(b"weights v1")
    return folder


def test_cache_root_follows_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LAS2_CACHE_DIR", str(tmp_path / "c"))
    assert cache_root() == tmp_path / "c"
    monkeypatch.delenv("LAS2_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root() == tmp_path / "xdg" / "las2"


def test_a_stored_graph_is_found_until_its_entry_goes_stale(tmp_path: Path, assets: Path) -> None:
    root = tmp_path / "cache"
    weights = assets / "las2_s.safetensors"
    graph = store_cached_graph("las2-s", weights, lambda path: path.write_bytes(b"graph"), root=root)
    assert graph.read_bytes() == b"graph" and graph.parent == root / "graphs"
    assert find_cached_graph(None, root, assets) == graph
    assert find_cached_graph("LAS2_S", root, assets) == graph  # spellings of the same model
    assert find_cached_graph("las2-m", root, assets) is None  # another model
    entry_file = root / "graphs" / "default.json"
    entry = json.loads(entry_file.read_text())
    entry_file.write_text(json.dumps({**entry, "las2_version": "0.0.0"}))
    assert find_cached_graph(None, root, assets) is None  # another las2 version exported it
    entry_file.write_text(json.dumps(entry))
    weights.write_bytes(b"weights v2")  # a release with new weights
    assert find_cached_graph(None, root, assets) is None
    weights.write_bytes(b"weights v1")
    assert find_cached_graph(None, root, assets) == graph
    entry_file.write_text("{not json")
    assert find_cached_graph(None, root, assets) is None
    entry_file.write_text(json.dumps(entry))
    graph.unlink()
    assert find_cached_graph(None, root, assets) is None


def test_a_failed_export_leaves_no_entry(tmp_path: Path, assets: Path) -> None:
    def fail(path: Path) -> None:
        path.write_bytes(b"half a graph")
        raise RuntimeError("the check failed")

    with pytest.raises(RuntimeError):
        store_cached_graph("las2-s", assets / "las2_s.safetensors", fail, root=tmp_path)
    assert not (tmp_path / "graphs" / "default.json").exists()
    assert list((tmp_path / "graphs").iterdir()) == []


@pytest.mark.parametrize(
    "options, used",
    [
        ({}, True),
        ({"device": "cpu"}, True),
        ({"name": "las2-s"}, True),
        ({"weights": "LAS2_S.pth"}, False),
        ({"weights": None}, False),
        ({"device": "cuda"}, False),
        ({"precision": "bf16"}, False),
        ({"compile": True}, False),
        ({"optimize": False}, False),
        ({"iters": 4}, False),
    ],
)
def test_the_graph_runs_only_with_the_default_options(options: dict, used: bool, monkeypatch) -> None:
    seen = []
    monkeypatch.setattr(graph_cache, "find_cached_graph", lambda name: seen.append(name) or Path("g.onnx"))
    monkeypatch.setattr(graph_cache, "gpu_possible", lambda: False)
    kwargs = {"name": None, "weights": "default", "device": "auto", **options}
    name, weights, device = kwargs.pop("name"), kwargs.pop("weights"), kwargs.pop("device")
    assert (quick_start_graph(name, weights, device, **kwargs) is not None) is used
    assert seen == ([name] if used else [])


def test_auto_device_keeps_pytorch_where_a_gpu_may_be_picked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(graph_cache, "find_cached_graph", lambda name: Path("g.onnx"))
    monkeypatch.setattr(graph_cache, "gpu_possible", lambda: True)
    assert quick_start_graph(None, "default", "auto") is None
    assert quick_start_graph(None, "default", "cpu") == Path("g.onnx")
    monkeypatch.setattr(graph_cache.importlib.util, "find_spec", lambda name: None)  # no onnxruntime installed
    assert quick_start_graph(None, "default", "cpu") is None


def test_export_cache_refuses_other_outputs_and_weights(tmp_path: Path, capsys) -> None:
    from las2.cli import main

    assert main(["export", "--cache", "-o", str(tmp_path / "x.onnx")]) == 2
    assert "drop -o" in capsys.readouterr().err
    assert main(["export", "--cache", "--weights", "random"]) == 2
    assert "shipped weights" in capsys.readouterr().err
    assert main(["export"]) == 2
    assert "-o FILE.onnx, or --cache" in capsys.readouterr().err


def _read_pfm(path: Path) -> np.ndarray:
    with open(path, "rb") as f:
        f.readline()
        width, height = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.fromfile(f, "<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(height, width))


@pytest.mark.slow
def test_predict_runs_the_cached_graph_without_torch(tmp_path: Path, motorcycle: Path) -> None:
    """``las2 export --cache`` once, then ``las2 predict`` runs onnxruntime alone: torch is never imported,
    the header names the graph, and the disparity is PyTorch's within the export tolerance."""
    pytest.importorskip("onnxruntime")
    left, right = str(motorcycle / "im0.png"), str(motorcycle / "im1.png")
    run = [sys.executable, "-m", "las2.cli"]
    subprocess.run([*run, "export", "--cache", "--height", "192", "--width", "320"], check=True, capture_output=True)
    code = (
        "import sys; from las2.cli import main; "
        f"rc = main(['predict', {left!r}, {right!r}, '-o', {str(tmp_path / 'ort')!r}, '--save', 'pfm']); "
        "print(rc, 'torch' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout.split()[-2:] == ["0", "False"], proc.stderr
    assert "as the onnxruntime graph cached in" in proc.stderr
    torch_run = [*run, "predict", left, right, "-o", str(tmp_path / "torch"), "--save", "pfm", "--runtime", "torch"]
    proc = subprocess.run(torch_run, capture_output=True, text=True, check=True)
    assert "onnxruntime" not in proc.stderr
    ort = _read_pfm(tmp_path / "ort" / "im0_disp.pfm")
    reference = _read_pfm(tmp_path / "torch" / "im0_disp.pfm")
    assert ort.shape == reference.shape
    assert np.abs(ort - reference).max() < 1e-2 and np.abs(ort - reference).mean() < 1e-3
