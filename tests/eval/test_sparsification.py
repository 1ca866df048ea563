"""Sparsification curves on hand-made inputs, the confidence summary, and ``las2 eval --confidence``."""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json

import numpy as np
import pytest

from las2.errors import InputError
from las2.eval.confidence import ConfidenceEvaluation, confidence_markdown
from las2.eval.protocol import get_protocol
from las2.eval.runner import evaluate
from las2.eval.sparsification import (
    DEFAULT_FRACTIONS,
    curve_auc,
    oracle_curve,
    random_curve,
    sparsification,
    sparsification_curve,
)

QUARTERS = (0.0, 0.25, 0.5, 0.75)
ERRORS = np.array([4.0, 3.0, 2.0, 1.0])


def test_default_fractions() -> None:
    assert len(DEFAULT_FRACTIONS) == 20 and DEFAULT_FRACTIONS[0] == 0.0 and DEFAULT_FRACTIONS[-1] == 0.95
    assert np.allclose(np.diff(DEFAULT_FRACTIONS), 0.05)


def test_perfect_ranking_is_the_oracle_and_the_reverse_is_worst() -> None:
    best = sparsification_curve(ERRORS, [0, 1, 2, 3], QUARTERS)  # the largest error is the least confident
    np.testing.assert_allclose(best, [2.5, 2.0, 1.5, 1.0])
    np.testing.assert_allclose(oracle_curve(ERRORS, QUARTERS), best)
    np.testing.assert_allclose(sparsification_curve(ERRORS, [3, 2, 1, 0], QUARTERS), [2.5, 3.0, 3.5, 4.0])


def test_ties_count_with_their_mean_error() -> None:
    # constant confidence = random removal in expectation
    np.testing.assert_allclose(sparsification_curve(ERRORS, np.ones(4), QUARTERS), [2.5] * 4)
    np.testing.assert_allclose(random_curve(ERRORS, QUARTERS), [2.5] * 4)
    # {4, 3} tied lowest: removing one of them removes 3.5 on average -> (6.5 - 0) / 3 left
    np.testing.assert_allclose(sparsification_curve(ERRORS, [0, 0, 1, 1], QUARTERS), [2.5, 6.5 / 3, 1.5, 1.5])
    # the order of the input does not matter
    perm = [2, 0, 3, 1]
    np.testing.assert_allclose(
        sparsification_curve(ERRORS[perm], np.array([0, 0, 1, 1])[perm], QUARTERS), [2.5, 6.5 / 3, 1.5, 1.5]
    )


def test_nan_confidence_ranks_lowest_and_infinite_errors_are_removed_first() -> None:
    np.testing.assert_allclose(sparsification_curve(ERRORS, [np.nan, 1, 2, 3], QUARTERS), [2.5, 2.0, 1.5, 1.0])
    err = np.array([np.inf, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(sparsification_curve(err, [0, 1, 1, 1], QUARTERS), [np.inf, 1, 1, 1])
    np.testing.assert_allclose(oracle_curve(err, QUARTERS), [np.inf, 1, 1, 1])
    assert np.isinf(sparsification_curve(err, [1, 1, 1, 1], QUARTERS)).all()


def test_auc_is_the_trapezoid_area() -> None:
    assert curve_auc([1.0, 1.0], (0.0, 0.5)) == pytest.approx(0.5)
    assert curve_auc([2.5, 2.0, 1.5, 1.0], QUARTERS) == pytest.approx(0.25 * (2.25 + 1.75 + 1.25))
    with pytest.raises(InputError):
        curve_auc([1.0, 2.0, 3.0], QUARTERS)
    for bad in ([0.5], [0.0, 1.0], [0.5, 0.25], [0.0, float("nan")]):
        with pytest.raises(InputError):
            sparsification_curve(ERRORS, ERRORS, bad)


def test_sparsification_of_maps_with_a_mask() -> None:
    gt = np.array([[10.0, 20.0, 30.0], [40.0, 0.0, 60.0]])  # 0 = no ground truth
    pred = gt + np.array([[4.0, -3.0, 2.0], [1.0, 99.0, 0.0]])
    conf = np.array([[0.1, 0.2, 0.3], [0.4, 0.0, 0.5]])
    s = sparsification(pred, gt, conf, fractions=(0.0, 0.2, 0.4))
    assert s.pixels == 5
    np.testing.assert_allclose(s.curve, [2.0, 1.5, 1.0])  # the confidence ranks the errors perfectly
    np.testing.assert_allclose(s.curve, s.oracle)
    assert s.excess_auc == pytest.approx(0.0) and s.random_auc == pytest.approx(0.8)
    assert s.mean_confidence == pytest.approx(0.3)
    mask = np.ones_like(gt, dtype=bool)
    mask[0, 0] = False
    assert sparsification(pred, gt, conf, mask, (0.0, 0.5)).pixels == 5  # a given mask decides (as in metrics)
    with pytest.raises(InputError):
        sparsification(pred, gt, conf[:, :2])


def test_confidence_evaluation_summary_and_markdown() -> None:
    gt = np.full((4, 4), 10.0)
    err = np.arange(16, dtype=np.float64).reshape(4, 4) / 4
    evaluation = ConfidenceEvaluation()
    row = evaluation.add("a", (gt + err, -err), gt + err, gt, np.ones((4, 4), bool))  # oracle confidence
    assert row["auc"] == pytest.approx(row["oracle_auc"]) and row["auc"] < row["random_auc"]
    evaluation.add("b", (gt + err, np.ones((4, 4))), gt + err, gt, np.ones((4, 4), bool))  # uninformative
    summary = evaluation.summary()
    assert summary["images"] == 2 and len(summary["curve"]) == len(summary["fractions"]) == 20
    b = summary["per_image"][1]
    assert b["auc"] == pytest.approx(b["random_auc"])
    assert summary["auc"] == pytest.approx((row["auc"] + b["auc"]) / 2)
    text = confidence_markdown({"model": "m", "confidence": summary})
    assert "| a | 16 |" in text and "| mean of 2 |" in text and "AUC − oracle" in text
    with pytest.raises(InputError, match="no confidence|gives none"):
        evaluation.add("c", gt, gt, gt, np.ones((4, 4), bool))


readers = pytest.importorskip("las2.data.readers", reason="needs the las2.data readers")


def test_evaluate_with_confidence_adds_rows_and_summary(tmp_path) -> None:
    from las2.eval.benchmark_sets import load_benchmark

    readers.write_fake_dataset("middlebury-h", tmp_path, num_samples=2, height=48, width=96)
    dataset = load_benchmark("middlebury-h", tmp_path)

    class NoisyMatcher:
        """Ground truth plus noise that grows to the right; the confidence knows it (or not)."""

        def __init__(self, informative: bool) -> None:
            self.informative = informative
            self.gt = {dataset[i]["left"].tobytes(): dataset[i]["disparity"] for i in range(len(dataset))}

        def predict(self, left, right):
            gt = np.nan_to_num(self.gt[left.tobytes()], posinf=0.0)
            noise = np.broadcast_to(np.linspace(0.0, 5.0, gt.shape[1]), gt.shape)
            conf = 1.0 - noise / 5.0 if self.informative else np.full(gt.shape, 0.5)
            return gt + noise, conf

    good = evaluate(NoisyMatcher(True), dataset, get_protocol("middlebury-h"), progress=False, confidence=True)
    flat = evaluate(NoisyMatcher(False), dataset, get_protocol("middlebury-h"), progress=False, confidence=True)
    assert good.confidence["images"] == 2 and {"auc", "oracle_auc", "random_auc", "conf_mean"} <= set(good.rows[0])
    assert good.confidence["auc_excess"] < 0.05 * good.confidence["random_auc"]
    assert flat.confidence["auc"] == pytest.approx(flat.confidence["random_auc"])
    assert (
        "confidence" in good.to_dict()
        and "confidence"
        not in evaluate(NoisyMatcher(True), dataset, get_protocol("middlebury-h"), progress=False).to_dict()
    )


def test_eval_command_confidence_writes_the_figures(tmp_path, capsys) -> None:
    pytest.importorskip("cv2", reason="runs the SGBM baseline (extra las2[sgbm])")
    from las2.commands import eval as eval_cmd

    root, out = tmp_path / "data", tmp_path / "out"
    readers.write_fake_dataset("eth3d", root, num_samples=2, height=48, width=96)
    parser = argparse.ArgumentParser()
    eval_cmd.add_arguments(parser)
    args = ["--dataset", "eth3d", "--root", str(root), "--model", "sgbm", "--save-dir", str(out)]
    assert eval_cmd.run(parser.parse_args([*args, "--confidence", "--no-progress"])) == 0
    doc = json.loads((out / "results.json").read_text())
    section = doc["confidence"]
    assert section["images"] == 2 and len(section["per_image"]) == 2
    for key in ("conf_mean", "auc", "oracle_auc", "random_auc", "auc_excess"):
        assert isinstance(section[key], float)
        assert all(isinstance(row[key], float) for row in doc["per_image"])
    assert section["oracle_auc"] <= section["auc"] + 1e-9
    with (out / "per_image.csv").open() as fh:
        assert "auc_excess" in next(csv.reader(fh))
    markdown = (out / "results.md").read_text()
    assert "Confidence of sgbm" in markdown and "| mean of 2 |" in markdown
    printed = capsys.readouterr().out
    assert "confidence (2 images, mean): AUC" in printed
    if importlib.util.find_spec("matplotlib") is not None:
        assert (out / "sparsification.png").stat().st_size > 1000
