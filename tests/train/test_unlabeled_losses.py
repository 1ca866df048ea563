"""Edge-aware smoothness and photometric reconstruction on constructed cases, and their trainer switches."""

from __future__ import annotations

import json

import pytest
import torch
from train_helpers import CONFIGS, TINY

from las2.train.config import load_config
from las2.train.trainer import Trainer
from las2.train.unlabeled_losses import (
    edge_aware_smoothness,
    photometric_loss,
    visible_mask,
    warp_right_to_left,
)


def _textured(h: int = 32, w: int = 64, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    base = torch.rand(1, 3, h, w + 16, generator=g) * 255.0
    return torch.nn.functional.avg_pool2d(base, 3, 1, 1)  # smooth enough for bilinear sampling


def test_smoothness_is_zero_for_a_constant_disparity_and_scale_free():
    left = _textured()
    assert edge_aware_smoothness(torch.full((1, 1, 32, 64), 7.0), left[..., :64]).item() == pytest.approx(0.0)
    ramp = torch.linspace(1.0, 20.0, 64).view(1, 1, 1, 64).expand(1, 1, 32, 64)
    a = edge_aware_smoothness(ramp, left[..., :64])
    b = edge_aware_smoothness(3.0 * ramp, left[..., :64])  # mean-normalised: shrinking the disparity does not pay
    assert a.item() > 0 and a.item() == pytest.approx(b.item(), rel=1e-5)


def test_smoothness_lets_a_disparity_edge_sit_on_an_image_edge():
    step = torch.zeros(1, 1, 16, 32)
    step[..., 16:] = 10.0
    step += 5.0
    flat = torch.full((1, 3, 16, 32), 100.0)
    edged = flat.clone()
    edged[..., 16:] = 200.0  # an image edge where the disparity jumps
    moved = flat.clone()
    moved[..., 8:] = 200.0  # an image edge elsewhere
    at_edge = edge_aware_smoothness(step, edged).item()
    assert at_edge < 0.05 * edge_aware_smoothness(step, flat).item()
    assert edge_aware_smoothness(step, moved).item() == pytest.approx(edge_aware_smoothness(step, flat).item())
    # α = 1 is the plain exp(−|∇I|) weight: a step of 100/255 frees the edge far less
    assert edge_aware_smoothness(step, edged, edge_scale=1.0).item() > 10 * at_edge


def test_sample_weights_select_samples():
    step = torch.zeros(2, 1, 16, 32)
    step[:, :, :, 16:] = 10.0
    step += 1.0
    img = torch.full((2, 3, 16, 32), 100.0)
    step[1] = 3.0  # the second sample is flat
    both = edge_aware_smoothness(step, img).item()
    first = edge_aware_smoothness(step, img, weight=torch.tensor([1.0, 0.0])).item()
    assert first == pytest.approx(2 * both, rel=1e-5)
    none = edge_aware_smoothness(step.requires_grad_(), img, weight=torch.zeros(2))
    none.backward()
    assert none.item() == 0.0 and step.grad is not None and not step.grad.any()


def test_warp_recovers_the_left_view_at_the_true_disparity():
    full = _textured(24, 80)
    d = 5.0
    left, right = full[..., 8:72], full[..., 13:77]  # right(x − d) = left(x)
    warped = warp_right_to_left(right, torch.full((1, 1, 24, 64), d))
    assert torch.allclose(warped[..., 8:], left[..., 8:], atol=1e-3)
    assert (warped[..., :4] == 0).all()  # x − d < 0: outside the right view


def test_photometric_loss_is_lowest_at_the_true_disparity_and_pulls_towards_it():
    full = _textured(24, 96, seed=3)
    left, right = full[..., 20:100], full[..., 26:106]  # right(x − 6) = left(x): true disparity 6 px
    losses = {d: photometric_loss(torch.full((1, 1, 24, 80), float(d)), left, right).item() for d in (3, 6, 9)}
    assert losses[6] < 0.01 and losses[3] > 40 * losses[6] and losses[9] > 40 * losses[6]  # border windows only
    disp = torch.full((1, 1, 24, 80), 5.0, requires_grad=True)
    photometric_loss(disp, left, right).backward()
    assert disp.grad.sum() < 0  # increasing the disparity towards 6 lowers the loss


def test_visible_mask_drops_the_matches_a_nearer_surface_covers():
    # background at 2 px, a foreground block at 10 px on columns 20..29 (landing on 10..19): the background on
    # columns 13..19 lands more than the 0.5 px margin right of the foreground's first landing, so it is covered
    disp = torch.full((1, 1, 1, 40), 2.0)
    disp[..., 20:30] = 10.0
    vis = visible_mask(disp)[0, 0, 0]
    assert not vis[:2].any()  # x − d < 0
    assert vis[2:13].all() and not vis[13:20].any() and vis[20:].all()


def _metrics(path):
    return [json.loads(x) for x in (path / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_stage3_switches_log_the_terms_only_when_on(stage1_run, pair_folder, tmp_path, quiet_run):
    from las2.data import build_dataset
    from las2.train.pseudo_label import FolderTeacher, generate_pseudo_labels

    pairs, teacher_dir = pair_folder
    labels = tmp_path / "labels"
    generate_pseudo_labels(build_dataset("folder", pairs), FolderTeacher(teacher_dir), labels, progress=False)
    common = [
        *TINY,
        "steps=4",
        f"model.weights={stage1_run / 'last.safetensors'}",
        f"data.train.0.root={pairs}",
        f"data.train.0.labels={labels}",
        "checkpoint.every=0",
        "log.every=1",
    ]
    cfg = load_config(CONFIGS / "cpu-tiny-stage3.yaml", [*common, "loss.smoothness=0.5", "loss.photometric=1.0"])
    quiet_run(Trainer(cfg, tmp_path / "on"))
    on = _metrics(tmp_path / "on")
    assert all(r["smoothness"] > 0 and r["photometric"] > 0 for r in on)
    # the total is the disparity term plus the weighted extra terms
    r = on[0]
    assert r["loss"] == pytest.approx(r["disp_final"] + 0.5 * r["smoothness"] + 1.0 * r["photometric"], rel=1e-4)
    quiet_run(Trainer(load_config(CONFIGS / "cpu-tiny-stage3.yaml", common), tmp_path / "off"))
    off = _metrics(tmp_path / "off")
    assert not any("smoothness" in r or "photometric" in r for r in off)
    assert off[0]["loss"] == pytest.approx(off[0]["disp_final"], rel=1e-5)
