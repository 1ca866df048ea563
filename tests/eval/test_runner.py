import csv
import json

import numpy as np
import pytest

from las2.errors import DatasetError, InputError
from las2.eval.protocol import get_protocol
from las2.eval.result_files import markdown_tables, summary_text, write_all
from las2.eval.runner import evaluate, scoring_mask


def _sample(gt, name, nonocc=None, weather=None, valid=None):
    gt = np.asarray(gt, dtype=np.float32)
    h, w = gt.shape
    img = np.zeros((h, w, 3), np.uint8)
    meta = {"name": name}
    if weather:
        meta["weather"] = weather
    return {
        "left": img,
        "right": img,
        "disparity": gt,
        "valid": (gt > 0) if valid is None else valid,
        "nonocc": nonocc,
        "meta": meta,
    }


class QueueMatcher:
    """Returns the given predictions in order (as (disparity, confidence) tuples)."""

    def __init__(self, preds):
        self.preds = list(preds)

    def predict(self, left, right):
        p = np.asarray(self.preds.pop(0), np.float32)
        return p, np.ones_like(p)


class OracleMatcher:
    """Returns the ground truth of the sample it is given (looked up through the left image's id)."""

    def __init__(self, samples):
        self.by_id = {id(s["left"]): s["disparity"] for s in samples}

    def predict(self, left, right):
        class Out:
            disparity = np.nan_to_num(self.by_id[id(left)], posinf=0.0)

        return Out()


class ListDataset:
    def __init__(self, items):
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        item = self.items[i]
        if isinstance(item, Exception):
            raise item
        return item


def _two_images():
    a = _sample(np.full((2, 2), 10.0), "a")
    b = _sample(np.full((2, 4), 10.0), "b")
    preds = [np.array([[10, 10], [10, 20]]), np.full((2, 4), 10.0)]
    return [a, b], preds


def test_kitti_aggregation_pooled_d1_and_per_image_epe():
    samples, preds = _two_images()
    res = evaluate(QueueMatcher(preds), samples, get_protocol("kitti2015"), progress=False)
    # one outlier (10 px, 100 %) among 4 + 8 pixels
    assert res.metrics["d1"] == pytest.approx(100 / 12)
    assert res.metrics["epe"] == pytest.approx((10 / 4 + 0) / 2)
    assert res.pooled["epe"] == pytest.approx(10 / 12)
    assert res.image_mean["d1"] == pytest.approx(12.5)
    assert res.counts["evaluated"] == 2
    assert [r["name"] for r in res.rows] == ["a", "b"]
    assert res.rows[0]["d1"] == pytest.approx(25.0)


def test_middlebury_means_over_images_on_nonocc_pixels():
    nonocc = np.array([[True, True], [True, False]])  # the wrong pixel is occluded
    a = _sample(np.full((2, 2), 10.0), "a", nonocc=nonocc)
    b = _sample(np.full((1, 2), 10.0), "b", nonocc=np.ones((1, 2), bool))
    preds = [np.array([[10, 10], [10, 20]]), np.array([[13.0, 10.0]])]
    res = evaluate(QueueMatcher(preds), [a, b], get_protocol("middlebury-h"), progress=False)
    assert res.metrics["bad2.0"] == pytest.approx((0 + 50) / 2)
    assert res.metrics["epe"] == pytest.approx((0 + 1.5) / 2)
    assert res.counts["nonocc_mask_missing"] == 0


def test_missing_nonocc_mask_is_reported_and_all_valid_pixels_scored():
    a = _sample(np.full((2, 2), 10.0), "a", nonocc=None)
    res = evaluate(QueueMatcher([np.array([[10, 10], [10, 20]])]), [a], get_protocol("eth3d"), progress=False)
    assert res.counts["nonocc_mask_missing"] == 1
    assert res.metrics["bad1.0"] == pytest.approx(25.0)
    assert "no non-occlusion mask" in summary_text(res.to_dict())


def test_max_disp_cap_drops_large_gt():
    gt = np.array([[10.0, 200.0]])
    sample = _sample(gt, "a")
    mask, _ = scoring_mask(sample, get_protocol("kitti2015"))
    assert mask.tolist() == [[True, False]]
    mask, _ = scoring_mask(sample, get_protocol("kitti2015", max_disp=256))
    assert mask.tolist() == [[True, True]]
    res = evaluate(QueueMatcher([np.array([[10.0, 0.0]])]), [sample], get_protocol("kitti2015"), progress=False)
    assert res.metrics["d1"] == 0.0


def test_valid_mask_of_the_sample_is_respected():
    gt = np.array([[10.0, 10.0]])
    sample = _sample(gt, "a", valid=np.array([[True, False]]))
    res = evaluate(QueueMatcher([np.array([[10.0, 50.0]])]), [sample], get_protocol("kitti2015"), progress=False)
    assert res.metrics["epe"] == 0.0


def test_partial_dataset_counts_missing_gt_and_failures():
    samples, preds = _two_images()
    no_gt = dict(samples[0], disparity=None)
    data = ListDataset([samples[0], no_gt, DatasetError("missing file x.png"), samples[1]])
    res = evaluate(QueueMatcher(preds), data, get_protocol("kitti2015"), progress=False)
    assert res.counts == {
        "listed": 4,
        "evaluated": 2,
        "no_ground_truth": 1,
        "no_scored_pixels": 0,
        "failed": 1,
        "nonocc_mask_missing": 0,
    }
    assert "missing file x.png" in res.failures[0]
    assert res.metrics["d1"] == pytest.approx(100 / 12)


def test_image_without_scored_pixels_is_counted_not_averaged():
    samples, preds = _two_images()
    empty = _sample(np.zeros((2, 2)), "empty")
    res = evaluate(
        QueueMatcher([preds[0], np.zeros((2, 2)), preds[1]]),
        [samples[0], empty, samples[1]],
        get_protocol("kitti2015"),
        progress=False,
    )
    assert res.counts["no_scored_pixels"] == 1
    assert res.metrics["epe"] == pytest.approx(1.25)


def test_drivingstereo_groups_by_weather():
    s1 = _sample(np.full((2, 2), 10.0), "s1", weather="sunny")
    s2 = _sample(np.full((2, 2), 10.0), "s2", weather="rainy")
    preds = [np.full((2, 2), 10.0), np.array([[10, 10], [10, 20]])]
    res = evaluate(QueueMatcher(preds), [s1, s2], get_protocol("drivingstereo-weather"), progress=False)
    assert set(res.groups) == {"sunny", "rainy"}
    assert res.groups["sunny"]["metrics"]["d1"] == 0.0
    assert res.groups["rainy"]["metrics"]["d1"] == pytest.approx(25.0)
    assert res.metrics["d1"] == pytest.approx(12.5)
    assert res.rows[1]["weather"] == "rainy"
    md = markdown_tables([res.to_dict()])
    assert "DrivingStereo weather sunny D1 (%)" in md.splitlines()[0]
    assert "DrivingStereo weather all D1 (%)" in md.splitlines()[0]


def test_ground_truth_as_prediction_scores_zero():
    samples = [_sample(np.full((3, 5), 7.5), "a"), _sample(np.linspace(1, 100, 12).reshape(3, 4), "b")]
    for name in ("kitti2012", "eth3d", "middlebury-q"):
        res = evaluate(OracleMatcher(samples), samples, get_protocol(name), progress=False)
        assert all(v == 0.0 for v in res.metrics.values()), (name, res.metrics)


def test_wrong_prediction_shape_raises():
    samples, _ = _two_images()
    with pytest.raises(InputError, match="shape"):
        evaluate(QueueMatcher([np.zeros((3, 3))]), samples[:1], get_protocol("kitti2015"), progress=False)


def test_limit_stops_early():
    samples, preds = _two_images()
    res = evaluate(QueueMatcher(preds), samples, get_protocol("kitti2015"), progress=False, limit=1)
    assert res.counts["evaluated"] == 1


def test_outputs_json_csv_markdown_and_images(tmp_path):
    samples, preds = _two_images()
    empty = _sample(np.zeros((2, 2)), "empty")
    res = evaluate(
        QueueMatcher([preds[0], np.zeros((2, 2)), preds[1]]),
        [samples[0], empty, samples[1]],
        get_protocol("kitti2015"),
        model_name="fake",
        progress=False,
        save_images_to=tmp_path / "images",
    )
    doc = res.to_dict()
    paths = write_all(doc, tmp_path)
    loaded = json.loads(paths["json"].read_text())  # NaN of the empty image written as null
    assert loaded["kind"] == "eval" and loaded["model"] == "fake" and loaded["dataset"] == "kitti2015"
    assert loaded["protocol"]["aggregation"] == {"d1": "pooled", "epe": "image_mean"}
    assert loaded["per_image"][1]["epe"] is None
    with paths["csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["name"] for r in rows] == ["a", "empty", "b"]
    assert float(rows[0]["d1"]) == pytest.approx(25.0)
    md = paths["markdown"].read_text()
    assert "| fake | 8.33 |" in md and "KITTI 2015 D1 (%)" in md and "pooled over pixels" in md
    pngs = sorted(p.name for p in (tmp_path / "images").iterdir())
    assert pngs == [
        "0000_a_disp.png",
        "0000_a_error.png",
        "0001_empty_disp.png",
        "0001_empty_error.png",
        "0002_b_disp.png",
        "0002_b_error.png",
    ]


def test_pairs_left_out_by_the_dataset_are_reported():
    samples, preds = _two_images()
    data = ListDataset(samples)
    data.incomplete = ["training/image_2/000007_10.png"]
    res = evaluate(QueueMatcher(preds), data, get_protocol("kitti2015"), progress=False)
    assert res.counts["incomplete_pairs_skipped"] == 1
    assert "left out 1 pair(s)" in summary_text(res.to_dict())


def test_boundary_band_metrics_in_rows_json_markdown_and_csv(tmp_path):
    step = np.full((12, 20), 10.0, np.float32)
    step[:, 10:] = 30.0  # one depth edge between x = 9 and 10: the band is x = 6..13 (radius 3)
    flat = np.full((12, 20), 10.0, np.float32)  # no discontinuity: no band
    pred = step.copy()
    pred[:, 7:10] = 30.0  # the foreground fattened by 3 px: 3 of the 8 band columns are 20 px off
    pred[:, 0] = 13.0  # one interior column 3 px off
    samples = [_sample(step, "step"), _sample(flat, "flat")]
    proto = get_protocol("middlebury-h")
    result = evaluate(QueueMatcher([pred, flat]), ListDataset(samples), proto, progress=False)
    row_step, row_flat = result.rows
    assert row_step["band_pixels"] == 12 * 8 and row_flat["band_pixels"] == 0
    assert row_step["band_bad2.0"] == pytest.approx(100 * 3 / 8)
    assert row_step["band_epe"] == pytest.approx(20 * 3 / 8)
    assert row_step["bad2.0"] == pytest.approx(100 * 4 / 20)  # the whole image: band and interior
    assert np.isnan(row_flat["band_bad2.0"])
    # averaged over the images that have a band only
    assert result.metrics["band_bad2.0"] == pytest.approx(100 * 3 / 8)
    assert result.pooled["band_epe"] == pytest.approx(20 * 3 / 8)
    paths = write_all(result.to_dict(), tmp_path)
    doc = json.loads(paths["json"].read_text())
    assert doc["metrics"]["band_bad2.0"] == pytest.approx(100 * 3 / 8) and doc["per_image"][1]["band_epe"] is None
    md = paths["markdown"].read_text()
    assert "Bad 2.0 (%) within 3 px of a depth edge" in md and "37.50" in md
    assert "boundary band (within 3 px of a ground-truth depth jump over 2 px, 1 images)" in md
    with paths["csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["band_bad2.0"] != "" and float(rows[0]["band_pixels"]) == 96


def test_no_band_metrics_where_no_image_has_a_depth_edge():
    flat = np.full((8, 8), 5.0, np.float32)
    result = evaluate(QueueMatcher([flat]), ListDataset([_sample(flat, "f")]), get_protocol("eth3d"), progress=False)
    assert "band_bad2.0" not in result.metrics and "Bad 2.0 (%) within" not in markdown_tables([result.to_dict()])
