"""Training: the LAS2 three-stage recipe for any stereo network that follows :mod:`las2.train.interface`.

Stages (presets shipped in ``las2/configs/``, named ``las2:NAME``; ``las2 train las2:NAME [key=value ...]``):

1. supervised on synthetic data (200K steps; LAS2-H from LAS2-M with the shared base frozen for 100K);
2. self-distillation from a frozen copy of the stage-1 weights on clean input, the student on perturbed input
   (50K steps; ``teacher.mode`` fixed / ema / copy);
3. real images with teacher pseudo-labels (``las2 pseudo-label``) and a clamped loss (200K steps).

Common recipe: AdamW, one-cycle schedule with peak LR 2e-4, total batch 128, 384×768 crops, max disparity 192.

Modules: :mod:`~las2.train.interface` (the model contract), :mod:`~las2.train.losses`,
:mod:`~las2.train.masks` (pseudo-label masks), :mod:`~las2.train.pseudo_label`, :mod:`~las2.train.config`,
:mod:`~las2.train.trainer` (the loop: DDP, AMP, accumulation, signals), :mod:`~las2.train.checkpoint`,
:mod:`~las2.train.batches` / :mod:`~las2.train.dataset_specs` (resumable data stream, dataset specs),
:mod:`~las2.train.teacher`, :mod:`~las2.train.schedule`, :mod:`~las2.train.monitor`,
:mod:`~las2.train.tiny_model` (a small second architecture used to show the recipe is model-agnostic).

Python use::

    from las2.train import Trainer, load_config
    cfg = load_config("las2:stage1-m", ["data.train.0.root=/data/SceneFlow"])
    Trainer(cfg, "runs/stage1-m").run()

Names below are imported lazily (this package imports torch).
"""

from __future__ import annotations

from las2._package import lazy_getattr

_LAZY = {
    "Trainer": "las2.train.trainer",
    "TrainResult": "las2.train.trainer",
    "TrainConfig": "las2.train.config",
    "load_config": "las2.train.config",
    "disparity_loss": "las2.train.losses",
    "feature_alignment_loss": "las2.train.losses",
    "masked_loss": "las2.train.losses",
    "supervision_mask": "las2.train.losses",
    "generate_pseudo_labels": "las2.train.pseudo_label",
    "make_teacher": "las2.train.pseudo_label",
    "compute_masks": "las2.train.pseudo_label",
    "TinyStereoNet": "las2.train.tiny_model",
    "run_model": "las2.train.interface",
}

__all__ = list(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY)
