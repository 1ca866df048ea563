import argparse
import json
import math

import numpy as np
import pytest

from las2.commands import eval as eval_cmd
from las2.errors import DatasetError
from las2.eval.benchmark_sets import load_benchmark
from las2.eval.protocol import PROTOCOLS, get_protocol
from las2.eval.runner import evaluate

readers = pytest.importorskip("las2.data.readers", reason="needs the las2.data readers")
pytest.importorskip("cv2", reason="these tests run the SGBM baseline (extra las2[sgbm])")


def _run(*argv):
    parser = argparse.ArgumentParser()
    eval_cmd.add_arguments(parser)
    return eval_cmd.run(parser.parse_args([*map(str, argv), "--no-progress"]))


class GroundTruthMatcher:
    """Predicts the ground truth of the sample whose left image it is given (invalid pixels as 0)."""

    def __init__(self, dataset):
        self.gt = {}
        for i in range(len(dataset)):
            s = dataset[i]
            self.gt[s["left"].tobytes()] = s["disparity"]

    def predict(self, left, right):
        return self.gt[left.tobytes()]


def _finite_metrics(doc):
    return all(v is not None and math.isfinite(v) for v in doc["metrics"].values())


@pytest.mark.parametrize("name", sorted(set(PROTOCOLS) - {"real-mix"}))
def test_eval_sgbm_on_fake_benchmark_writes_outputs(tmp_path, name, capsys):
    root = tmp_path / "data"
    readers.write_fake_dataset(name, root, num_samples=2, height=48, width=96)
    out = tmp_path / "out"
    assert _run("--dataset", name, "--root", root, "--model", "sgbm", "--save-dir", out, "--save-images") == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["dataset"] == name and doc["model"] == "sgbm"
    assert doc["counts"]["evaluated"] == 2 and _finite_metrics(doc)
    assert len(doc["per_image"]) == 2
    assert (out / "per_image.csv").read_text().count("\n") == 3
    assert len(list((out / "images").glob("*_error.png"))) == 2
    text = capsys.readouterr().out
    assert "| sgbm |" in text and "2 evaluated of 2 listed" in text
    if name == "drivingstereo-weather":
        assert set(doc["groups"]) == {"sunny"}


@pytest.mark.parametrize("name", ["kitti2015", "eth3d", "middlebury-h", "drivingstereo-weather"])
def test_ground_truth_against_itself_is_zero(tmp_path, name):
    readers.write_fake_dataset(name, tmp_path, num_samples=2, height=48, width=96)
    ds = load_benchmark(name, tmp_path)
    res = evaluate(GroundTruthMatcher(ds), ds, get_protocol(name), progress=False)
    assert res.counts["evaluated"] == 2
    assert res.metrics and all(v == 0.0 for v in res.metrics.values()), res.metrics


def test_wrong_root_shows_expected_layout(tmp_path):
    with pytest.raises(DatasetError) as info:
        _run("--dataset", "kitti2015", "--root", tmp_path, "--model", "sgbm", "--save-dir", tmp_path / "o")
    message = str(info.value)
    assert "Expected layout" in message and "image_2" in message and "disp_occ_0" in message
    with pytest.raises(DatasetError, match="not found"):
        _run("--dataset", "eth3d", "--root", tmp_path / "nowhere", "--model", "sgbm")


def test_partial_dataset_evaluates_what_exists(tmp_path, capsys):
    root = tmp_path / "kitti"
    readers.write_fake_dataset("kitti2015", root, num_samples=3, height=48, width=96)
    (root / "training" / "disp_occ_0" / "000001_10.png").unlink()  # a pair without ground truth
    out = tmp_path / "out"
    assert _run("--dataset", "kitti2015", "--root", root, "--model", "sgbm", "--save-dir", out) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["counts"]["listed"] == 3
    assert doc["counts"]["evaluated"] == 2 and doc["counts"]["no_ground_truth"] == 1
    assert [r["name"] for r in doc["per_image"]] == ["000000_10", "000002_10"]
    assert "no ground truth 1" in capsys.readouterr().out


def _shared_benchmarks(shared_dir):
    data = shared_dir / "data"
    return {
        "kitti2015": data / "KITTI2015",
        "eth3d": data / "ETH3D",
        "middlebury-q": data / "MiddEval3",
    }


@pytest.mark.parametrize("name", ["kitti2015", "eth3d", "middlebury-q"])
def test_real_samples_sgbm_finite_and_ground_truth_zero(shared_dir, tmp_path, name):
    root = _shared_benchmarks(shared_dir)[name]
    out = tmp_path / name
    assert _run("--dataset", name, "--root", root, "--model", "sgbm", "--save-dir", out) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["counts"]["evaluated"] == 1 and _finite_metrics(doc)
    # SGBM is a real matcher: clearly better than chance, clearly worse than perfect
    assert 0.0 < doc["metrics"]["epe"] < 10.0
    ds = load_benchmark(name, root)
    res = evaluate(GroundTruthMatcher(ds), ds, get_protocol(name), progress=False)
    assert all(v == 0.0 for v in res.metrics.values())
    if name == "eth3d":  # the shared ETH3D sample ships without mask0nocc.png
        assert doc["counts"]["nonocc_mask_missing"] == 1
    else:
        assert doc["counts"]["nonocc_mask_missing"] == 0
    scored = doc["per_image"][0]["scored_pixels"]
    sample = ds[0]
    assert 0 < scored <= int(np.count_nonzero(sample["valid"]))


def _fake_real_mix(root):
    from las2.eval.benchmark_sets import REAL_MIX_PARTS

    for i, (name, folder) in enumerate(REAL_MIX_PARTS):
        readers.write_fake_dataset(name, root / folder, num_samples=1, height=48, width=96, seed=i)


def test_real_mix_gathers_parts_and_skimage(tmp_path):
    _fake_real_mix(tmp_path)
    ds = load_benchmark("real-mix", tmp_path)
    names = [ds[i]["meta"]["name"] for i in range(len(ds))]
    assert len(ds) == 4 and names[-1] == "skimage/Motorcycle"
    assert [n.split("/")[0] for n in names[:3]] == ["middlebury-q", "eth3d", "kitti2015"]
    moto = ds[3]
    assert moto["left"].shape == (500, 741, 3) and moto["disparity"].shape == (500, 741)
    assert 0.9 < moto["valid"].mean() < 1.0  # the unknown (inf) pixels are not valid
    res = evaluate(GroundTruthMatcher(ds), ds, get_protocol("real-mix"), progress=False)
    assert res.counts["evaluated"] == 4 and all(v == 0.0 for v in res.metrics.values())
    # a missing part is left out, not an error; nothing at all (and no skimage) is
    (tmp_path / "lone").mkdir()
    only_skimage = load_benchmark("real-mix", tmp_path / "lone")
    assert len(only_skimage) == 1 and len(only_skimage.missing) == 3
    with pytest.raises(DatasetError, match="holds none"):
        load_benchmark("real-mix", tmp_path / "lone", include_skimage=False)


def test_real_mix_scores_bad2_everywhere(tmp_path):
    proto = get_protocol("real-mix")
    assert proto.metrics == ("bad2.0", "epe") and proto.use_nonocc


def test_sgbm_ground_truth_range_uses_each_images_range(tmp_path):
    from las2.eval.matchers import GroundTruthRangeSGBM

    _fake_real_mix(tmp_path)
    ds = load_benchmark("real-mix", tmp_path, include_skimage=False)
    oracle = GroundTruthRangeSGBM()
    with pytest.raises(TypeError, match="ground truth"):
        oracle.predict(ds[0]["left"], ds[0]["right"])
    sample = ds[0]
    pred = oracle.predict_sample(sample)
    gt, valid = sample["disparity"], sample["valid"] & np.isfinite(sample["disparity"]) & (sample["disparity"] > 0)
    assert oracle.last_range == pytest.approx((float(gt[valid].min()), float(gt[valid].max())))
    assert pred.disparity.shape == gt.shape
    out = tmp_path / "out"
    assert _run("--dataset", "real-mix", "--root", tmp_path, "--model", "sgbm", "--sgbm-range", "gt",
                "--save-dir", out) == 0  # fmt: skip
    doc = json.loads((out / "results.json").read_text())
    assert doc["model"] == "sgbm-gt-range" and doc["counts"]["evaluated"] == 4 and _finite_metrics(doc)
    from las2.errors import InputError

    with pytest.raises(InputError, match="sgbm only"):
        _run("--dataset", "real-mix", "--root", tmp_path, "--model", "las2-s", "--sgbm-range", "gt")


def test_real_mix_on_shared_samples(shared_dir, tmp_path):
    ds = load_benchmark("real-mix", shared_dir / "data")
    assert len(ds) == 4 and not ds.missing
    names = [ds[i]["meta"]["name"] for i in range(len(ds))]
    assert names == ["middlebury-q/Motorcycle", "eth3d/playground_1l", "kitti2015/000046_10", "skimage/Motorcycle"]
