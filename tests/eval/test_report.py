import argparse
import json

import numpy as np
import pytest

from las2.commands import report
from las2.errors import InputError
from las2.eval.plot import accuracy_latency_points, split_records
from las2.eval.protocol import get_protocol
from las2.eval.runner import evaluate


class ConstMatcher:
    def __init__(self, offset):
        self.offset = offset

    def predict(self, left, right):
        return np.full(left.shape[:2], 10.0 + self.offset, np.float32)


def _eval_doc(model, offset, dataset="kitti2015"):
    gt = np.full((4, 4), 10.0, np.float32)
    sample = {
        "left": np.zeros((4, 4, 3), np.uint8),
        "right": np.zeros((4, 4, 3), np.uint8),
        "disparity": gt,
        "valid": gt > 0,
        "nonocc": gt > 0,
        "meta": {"name": "x"},
    }
    return evaluate(ConstMatcher(offset), [sample], get_protocol(dataset), model_name=model, progress=False).to_dict()


def _bench_doc(*pairs):
    return {
        "kind": "bench",
        "results": [
            {
                "model": m,
                "device": "cpu",
                "device_name": "test cpu",
                "height": 384,
                "width": 1248,
                "latency_ms": {"median": ms, "mean": ms, "p90": ms, "min": ms},
            }
            for m, ms in pairs
        ],
    }


def test_points_match_models_by_name():
    evals, benches = split_records([_eval_doc("a", 5.0), _eval_doc("b", 0.0), _bench_doc(("a", 10.0), ("c", 1.0))])
    pts = accuracy_latency_points(evals, benches)
    assert list(pts) == ["kitti2015"]
    assert [(p["model"], p["latency_ms"], p["value"]) for p in pts["kitti2015"]] == [("a", 10.0, 100.0)]
    with pytest.raises(InputError):
        split_records([{"kind": "other"}])


def test_report_command_writes_figure_and_table(tmp_path, capsys):
    pytest.importorskip("matplotlib", reason="las2 report needs matplotlib (extra las2[report])")
    files = []
    docs = [
        _eval_doc("las2-s", 5.0),
        _eval_doc("sgbm", 1.0),
        _eval_doc("las2-s", 0.0, "eth3d"),
        _bench_doc(("las2-s", 20.0), ("sgbm", 80.0)),
    ]
    for i, doc in enumerate(docs):
        files.append(tmp_path / f"{i}.json")
        files[-1].write_text(json.dumps(doc))
    parser = argparse.ArgumentParser()
    report.add_arguments(parser)
    out, table = tmp_path / "fig.png", tmp_path / "table.md"
    args = parser.parse_args([*map(str, files), "--out", str(out), "--table", str(table)])
    assert report.run(args) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    md = table.read_text()
    header = md.splitlines()[0]
    assert header.index("KITTI 2015 D1") < header.index("ETH3D Bad 1.0")  # paper order
    assert "| las2-s | 100.00 | 0.00 |" in md and "| sgbm | 0.00 | – |" in md


def test_report_command_bad_files(tmp_path):
    parser = argparse.ArgumentParser()
    report.add_arguments(parser)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        report.run(parser.parse_args([str(bad)]))
    with pytest.raises(InputError, match="no such file"):
        report.run(parser.parse_args([str(tmp_path / "missing.json")]))
