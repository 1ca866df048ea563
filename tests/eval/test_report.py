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


def test_methods_without_latency_are_marked_not_dropped(tmp_path, capsys):
    from las2.eval.plot import points_without_latency

    evals, benches = split_records(
        [_eval_doc("las2-s", 5.0, "real-mix"), _eval_doc("sgbm", 1.0, "real-mix"), _bench_doc(("las2-s", 20.0))]
    )
    assert points_without_latency(evals, benches) == {"real-mix": [{"model": "sgbm", "value": 0.0, "metric": "bad2.0"}]}
    pytest.importorskip("matplotlib", reason="las2 report needs matplotlib (extra las2[report])")
    from las2.eval.plot import accuracy_latency_figure

    fig = accuracy_latency_figure(evals, benches)
    texts = [t.get_text() for t in fig.findobj(lambda a: hasattr(a, "get_text"))]
    assert "sgbm (no latency)" in texts
    assert any("no latency" in t and "sgbm" in t for t in texts if t != "sgbm (no latency)")  # the footnote
    (ax,) = fig.axes
    assert any(line.get_linestyle() == "--" and list(line.get_ydata()) == [0.0, 0.0] for line in ax.get_lines())

    files = []
    for i, doc in enumerate([_eval_doc("las2-s", 5.0, "real-mix"), _eval_doc("sgbm", 1.0, "real-mix")]):
        files.append(tmp_path / f"{i}.json")
        files[-1].write_text(json.dumps(doc))
    files.append(tmp_path / "bench.json")
    files[-1].write_text(json.dumps(_bench_doc(("las2-s", 20.0))))
    parser = argparse.ArgumentParser()
    report.add_arguments(parser)
    assert report.run(parser.parse_args([*map(str, files), "--out", str(tmp_path / "f.png")])) == 0
    assert "no latency (no bench entry), drawn as dashed lines: sgbm" in capsys.readouterr().out


@pytest.mark.parametrize("datasets", [["real-mix"], ["kitti2015", "eth3d", "real-mix"]])
def test_titles_fit_inside_the_figure(datasets):
    """The real-mix title (about 70 characters) was cut off on both sides of its panel."""
    pytest.importorskip("matplotlib", reason="las2 report needs matplotlib (extra las2[report])")
    from las2.eval.plot import accuracy_latency_figure

    docs = [_eval_doc("las2-s", 1.0, d) for d in datasets] + [_bench_doc(("las2-s", 20.0))]
    fig = accuracy_latency_figure(*split_records(docs))
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    titles = [ax.title for ax in fig.axes] + [fig._suptitle]
    assert any("Real pairs" in t.get_text() for t in titles)
    for title in titles:
        box = title.get_window_extent(renderer)
        assert box.x0 >= 0 and box.x1 <= width and box.y1 <= height, (title.get_text(), box, width)
    for ax in fig.axes:  # and titles of neighbouring panels do not overlap
        for other in fig.axes:
            if ax is not other:
                assert not ax.title.get_window_extent(renderer).overlaps(other.title.get_window_extent(renderer))
