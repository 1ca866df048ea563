"""Pseudo-label generation: teachers, the flip trick, written files, the stage-3 dataset, the command."""

from __future__ import annotations

import argparse
import json
from types import SimpleNamespace

import numpy as np
import pytest

from las2.data import build_dataset, formats
from las2.train.pseudo_label import (
    FolderTeacher,
    MatcherTeacher,
    compute_masks,
    generate_pseudo_labels,
    make_teacher,
    read_pseudo_label,
)


class RecordingMatcher:
    """Returns the red channel of its left input as 'disparity' and records its inputs."""

    def __init__(self):
        self.calls = []

    def predict(self, left, right):
        self.calls.append((left.copy(), right.copy()))
        return SimpleNamespace(disparity=left[..., 0].astype(np.float32))


def test_flip_trick_mirrors_and_swaps_the_views():
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (4, 6, 3), dtype=np.uint8)
    right = rng.integers(0, 255, (4, 6, 3), dtype=np.uint8)
    matcher = RecordingMatcher()
    d_left, d_right = MatcherTeacher(matcher)(left, right, "x")
    (l0, r0), (l1, r1) = matcher.calls
    assert np.array_equal(l0, left) and np.array_equal(r0, right)
    assert np.array_equal(l1, right[:, ::-1]) and np.array_equal(r1, left[:, ::-1])
    # D_R = flip(T(flip(R), flip(L))): here T returns its left input's red channel, so D_R = red(R)
    assert np.array_equal(d_right, right[..., 0].astype(np.float32))
    assert np.array_equal(d_left, left[..., 0].astype(np.float32))


def test_flip_trick_with_sgbm_recovers_the_right_disparity():
    pytest.importorskip("cv2")
    from las2.data.synthetic import render_pair
    from las2.inference.sgbm import SGBMMatcher

    s = render_pair(7, 128, 256, return_right_disparity=True, textures="procedural")
    _, d_right = MatcherTeacher(SGBMMatcher(max_disp=80))(s["left"], s["right"], "x")
    err = np.abs(d_right - s["disparity_right"])[:, 80:]  # away from the unmatched border
    assert np.median(err) < 1.0
    assert np.median(np.abs(d_right - s["disparity_right"][:, ::-1])[:, 80:]) > np.median(err)


def test_generate_writes_labels_masks_and_report(pair_folder, tmp_path):
    pairs, teacher_dir = pair_folder
    out = tmp_path / "labels"
    dataset = build_dataset("folder", pairs)
    report = generate_pseudo_labels(dataset, FolderTeacher(teacher_dir), out, progress=False, sky="none")
    names = sorted(p.name for p in pairs.iterdir())
    assert [r["name"] for r in report.rows] == names
    for name in names:
        for f in ("disp0.pfm", "disp1.pfm", "mask0.png", "mask0_lr.png", "mask0_edge.png", "mask0_sky.png"):
            assert (out / name / f).is_file(), f
    summary = json.loads((out / "pseudo_labels.json").read_text())
    assert summary["pairs"] == 6 and set(summary["mean_kept_fraction"]) == {"lr", "edge", "sky", "final"}
    means = report.means()
    assert means["sky"] == 1.0  # --sky none
    assert 0.6 < means["lr"] < 1.0 and 0.6 < means["edge"] < 1.0
    assert means["final"] <= min(means["lr"], means["edge"])
    # exact teacher disparities: the pseudo-label equals the ground truth where it is kept
    disp, keep = read_pseudo_label(out / names[0])
    gt = formats.read_pfm(teacher_dir / names[0] / "disp0.pfm")
    assert np.array_equal(disp[keep], gt[keep]) and (disp[~keep] == 0).all()
    mask_lr = formats.read_mask_png(out / names[0] / "mask0_lr.png") > 0
    assert keep.mean() == pytest.approx(report.rows[0]["final"]) and mask_lr.mean() == pytest.approx(
        report.rows[0]["lr"]
    )
    assert "MEAN" in (out / "pseudo_labels.tsv").read_text()


def test_pseudo_label_dataset_serves_labels_as_ground_truth(pair_folder, tmp_path):
    from las2.train.dataset_specs import build_dataset_from_spec

    pairs, teacher_dir = pair_folder
    out = tmp_path / "labels"
    generate_pseudo_labels(build_dataset("folder", pairs), FolderTeacher(teacher_dir), out, progress=False, limit=3)
    ds = build_dataset_from_spec({"name": "pseudo", "root": str(pairs), "labels": str(out)})
    assert len(ds) == 3  # only the labelled pairs
    sample = ds[1]
    disp, keep = read_pseudo_label(out / sample["meta"]["name"])
    assert np.array_equal(sample["disparity"], disp) and np.array_equal(sample["valid"], keep)
    assert sample["left"].shape == (64, 128, 3)


def test_folder_teacher_without_right_view_and_png16(pair_folder, tmp_path):
    pairs, teacher_dir = pair_folder
    name = "pair00"
    png_dir = tmp_path / "teacher_png"
    gt = formats.read_pfm(teacher_dir / name / "disp0.pfm")
    formats.write_png_uint16(png_dir / f"{name}.png", np.round(gt * 256).astype(np.uint16))
    d_left, d_right = FolderTeacher(png_dir)(np.zeros((64, 128, 3), np.uint8), None, name)
    assert d_right is None and np.allclose(d_left[gt > 0], gt[gt > 0], atol=1 / 512)
    masks = compute_masks(np.zeros((64, 128, 3), np.uint8), d_left, None, sky="none")
    assert masks["lr"].all()
    with pytest.raises(Exception, match="no teacher disparity"):
        FolderTeacher(png_dir)(np.zeros((64, 128, 3), np.uint8), None, "unknown")


def test_user_sky_masks(tmp_path):
    sky = np.zeros((8, 10), np.uint8)
    sky[:3] = 255
    formats.write_image(tmp_path / "sky" / "p.png", sky)
    disp = np.full((8, 10), 5.0, np.float32)
    masks = compute_masks(np.zeros((8, 10, 3), np.uint8), disp, disp, sky=tmp_path / "sky", name="p")
    assert not masks["sky"][:3].any() and masks["sky"][3:].all() and not masks["final"][:3].any()


@pytest.mark.slow
def test_teacher_from_training_checkpoint(stage1_run, pair_folder):
    teacher = make_teacher(str(stage1_run / "last.pt"))
    sample = build_dataset("folder", pair_folder[0])[0]
    d_left, d_right = teacher(sample["left"], sample["right"], "pair00")
    assert d_left.shape == d_right.shape == (64, 128) and np.isfinite(d_left).all()
    assert np.median(np.abs(d_left - formats.read_pfm(pair_folder[1] / "pair00" / "disp0.pfm"))) < 10


def _command(argv):
    from las2.commands import pseudo_label as command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return command.run(parser.parse_args([str(a) for a in argv]))


def test_command_with_sgbm_teacher(pair_folder, tmp_path, capsys):
    pytest.importorskip("cv2")
    out = tmp_path / "sgbm"
    assert _command([pair_folder[0], "--teacher", "sgbm", "--out", out, "--no-progress", "--format", "png16"]) == 0
    printed = capsys.readouterr().out
    assert "6 pairs labelled" in printed and "mean kept-pixel fraction: lr" in printed
    assert (out / "pair03" / "disp0.png").is_file() and (out / "pair03" / "disp1.png").is_file()
    disp, keep = read_pseudo_label(out / "pair03")
    assert keep.any() and disp.dtype == np.float32


def test_command_with_a_las2_model_teacher(pair_folder, tmp_path):
    import las2
    from las2.train.checkpoint import save_weights_atomic

    save_weights_atomic(las2.create_model("las2-s").state_dict(), tmp_path / "s.safetensors", {})
    out = tmp_path / "las2s"
    argv = [pair_folder[0], "--teacher", "las2-s", "--out", out, "--no-progress", "--limit", "1", "--sky", "none"]
    assert _command([*argv, "--weights", tmp_path / "s.safetensors"]) == 0
    disp, _ = read_pseudo_label(out / "pair00")
    assert disp.shape == (64, 128)
    from las2.errors import InputError

    with pytest.raises(InputError, match="needs weights"):
        _command(argv)


def test_command_errors(tmp_path):
    from las2.errors import InputError

    with pytest.raises(InputError, match="not found"):
        _command([tmp_path / "missing", "--teacher", "sgbm", "--out", tmp_path / "o"])
    with pytest.raises(InputError, match="--sky"):
        _command([tmp_path, "--teacher", "sgbm", "--out", tmp_path / "o", "--sky", "nowhere"])


def test_on_a_real_unlabeled_pair(shared_dir, tmp_path):
    pytest.importorskip("cv2")
    root = shared_dir / "data" / "unlabeled"
    if not root.is_dir():
        pytest.skip(f"{root} not found")
    out = tmp_path / "real"
    pairs = build_dataset("folder", root)
    index = next(i for i in range(len(pairs)) if "playground_1s" in pairs[i]["meta"]["name"])
    report = generate_pseudo_labels([pairs[index]], make_teacher("sgbm"), out, progress=False)
    row = report.rows[0]
    assert 0.2 < row["lr"] < 1.0 and 0.5 < row["edge"] < 1.0 and row["final"] > 0.1


def test_edge_mask_options_of_compute_masks():
    from las2.errors import InputError

    disp = np.full((20, 40), 10.0, np.float32)
    disp[:, 20:] = 30.0
    left = np.full((20, 40, 3), 128, np.uint8)
    image = compute_masks(left, disp, None, sky="none", edge="image")
    none = compute_masks(left, disp, None, sky="none", edge="none")
    by_disp = compute_masks(left, disp, None, sky="none", edge="disparity")
    assert none["edge"].all() and none["final"].all()
    assert not image["edge"][:, 20].any() and not by_disp["edge"][:, 20].any()
    assert np.array_equal(by_disp["final"], by_disp["edge"])
    with pytest.raises(InputError, match="unknown edge mask"):
        compute_masks(left, disp, None, sky="none", edge="sobel")


def test_label_policy_is_recorded_and_checked(pair_folder, tmp_path):
    from las2.errors import DatasetError, InputError
    from las2.train.pseudo_label import DEFAULT_POLICY, check_label_policy

    pairs, teacher_dir = pair_folder
    dataset = build_dataset("folder", pairs)
    out = tmp_path / "noedge"
    r_none = generate_pseudo_labels(dataset, FolderTeacher(teacher_dir), out, progress=False, edge="none", limit=2)
    assert json.loads((out / "pseudo_labels.json").read_text())["policy"]["edge"] == "none"
    check_label_policy(out, {"edge": "none"})
    check_label_policy(out, {"edge": "none", "lr_threshold": 1})  # 1 and 1.0 are the same option
    with pytest.raises(DatasetError, match="edge 'none' \\(asked 'image'\\)"):
        check_label_policy(out, {})
    with pytest.raises(InputError, match="unknown label_policy"):
        check_label_policy(out, {"edges": "none"})
    r_image = generate_pseudo_labels(dataset, FolderTeacher(teacher_dir), tmp_path / "img", progress=False, limit=2)
    assert r_none.means()["edge"] == 1.0 and r_image.means()["edge"] < 1.0
    (tmp_path / "old").mkdir()  # a folder without a recorded policy was written with the defaults
    check_label_policy(tmp_path / "old", dict(DEFAULT_POLICY))


def test_pseudo_spec_refuses_labels_of_another_policy(pair_folder, tmp_path):
    from las2.errors import DatasetError
    from las2.train.dataset_specs import build_dataset_from_spec

    pairs, teacher_dir = pair_folder
    out = tmp_path / "labels"
    generate_pseudo_labels(build_dataset("folder", pairs), FolderTeacher(teacher_dir), out, progress=False)
    spec = {"name": "pseudo", "root": str(pairs), "labels": str(out), "label_policy": {"edge": "none"}}
    with pytest.raises(DatasetError, match="other mask options"):
        build_dataset_from_spec(dict(spec))
    ds = build_dataset_from_spec({**spec, "label_policy": {"edge": "image"}})
    assert ds[0]["meta"]["pseudo_label"] is True


def test_command_edge_mask_choices_follow_the_library():
    from las2.commands.pseudo_label import EDGE_MASK_CHOICES
    from las2.train.pseudo_label import EDGE_MASKS

    assert EDGE_MASK_CHOICES == EDGE_MASKS
