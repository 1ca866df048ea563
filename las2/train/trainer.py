"""The training loop shared by the three LAS2 stages.

One optimiser step: fetch ``accumulation`` micro-batches, count the supervised pixels of the whole global batch
(all micro-batches of all processes), then forward/backward each micro-batch with its masked loss divided by
that global count (so the objective is exactly the one of a single big batch, whatever the split), clip the
gradient norm, step AdamW, set the one-cycle learning rate, update the stage-2 teacher.

Stages (``cfg.stage``):

1. supervised on synthetic data: :func:`las2.train.losses.disparity_loss` (S/M/L: final smooth-L1;
   H: sequence loss). LAS2-H may keep ``model.freeze`` modules frozen for ``model.freeze_steps`` steps.
2. self-distillation: the student sees the perturbed views (``left_student``/``right_student`` from the data
   pipeline), a frozen teacher (:class:`las2.train.teacher.Teacher`) the clean ones; loss =
   ``disparity_weight · L_disp(student, gt) + feature_weight · L_feat`` with
   :func:`las2.train.losses.feature_alignment_loss` averaged over both views.
3. real data with pseudo-labels: the disparity loss with per-pixel clamping at ``loss.clamp`` (τ = 10 px) over
   the pseudo-label mask M (the dataset's ``valid``).

Interruption: SIGINT/SIGTERM finish the current step, save ``last.pt`` and return ``interrupted=True``.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from las2.atomic import atomic_write
from las2.deploy.precision import resolve_training_amp
from las2.deploy.runtime import amp_dtype
from las2.errors import CheckpointError, InputError
from las2.train import checkpoint as ckpt_io
from las2.train import distributed as dist_util
from las2.train.build import build_model, set_frozen
from las2.train.config import TrainConfig, dump_config
from las2.train.ema import ModelEma
from las2.train.interface import ModelOutput, run_model
from las2.train.losses import disparity_loss, endpoint_error, feature_alignment_loss, supervision_mask
from las2.train.monitor import Monitor
from las2.train.schedule import OneCycleSchedule
from las2.train.teacher import Teacher


@dataclass
class TrainResult:
    """Outcome of :meth:`Trainer.run`: optimiser steps done, whether a signal stopped it, the checkpoint."""

    step: int
    interrupted: bool
    checkpoint: Path | None
    last_loss: float | None
    out_dir: Path
    signal: int | None = None


_IMAGE_KEYS = ("left", "right", "left_student", "right_student")


def _seed_process(seed: int, rank: int, step: int) -> None:
    """Seed torch, numpy and ``random`` differently per process (and per resume step without saved states)."""
    import random

    mixed = int(np.random.SeedSequence([seed, rank, step]).generate_state(1)[0])
    torch.manual_seed(mixed)
    np.random.seed(mixed)
    random.seed(mixed)


class Trainer:
    """Runs one training stage described by a :class:`TrainConfig`.

    Args:
        cfg: the configuration (presets: ``las2:NAME``, see :mod:`las2.train.config`).
        out_dir: run folder (checkpoints, ``metrics.jsonl``, ``config.yaml``, TensorBoard events).
        max_steps: stop after this many optimiser steps in total (default: ``cfg.steps``, the schedule length).
        max_minutes: stop (saving ``last.pt``, resumable) after the first step that ends this many minutes of
            wall time after the start, so a run fits a fixed time slot; all processes stop at the same step.
        resume: a checkpoint path, or ``"auto"`` for ``out_dir/last.pt``; None starts from scratch.
        model: an already built network following :mod:`las2.train.interface` (default: from ``cfg.model``).
        train_set: an already built dataset of sample dicts (default: from ``cfg.data.train``).
        log: function receiving one-line messages (default: print to stderr).
    """

    def __init__(
        self,
        cfg: TrainConfig,
        out_dir: str | Path,
        *,
        max_steps: int | None = None,
        max_minutes: float | None = None,
        resume: str | Path | None = None,
        model: nn.Module | None = None,
        train_set: Any = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.out_dir = Path(out_dir)
        self.max_steps = max_steps
        self.max_minutes = max_minutes
        self.resume = resume
        self._model = model
        self._train_set = train_set
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self._signal: int | None = None
        self._rng_restored = False

    # ------------------------------------------------------------------ setup
    def run(self) -> TrainResult:
        """Train until ``max_steps`` (or a signal); returns a :class:`TrainResult`."""
        info = dist_util.setup(self.cfg.device)
        try:
            return self._run(info)
        finally:
            dist_util.teardown(info)

    def _build(self, info: dist_util.DistInfo) -> None:
        cfg = self.cfg
        torch.manual_seed(cfg.seed)  # identical initial weights on every process
        model = self._model if self._model is not None else build_model(cfg.model)
        model = model.to(info.device)
        if cfg.model.channels_last:
            model = model.to(memory_format=torch.channels_last)
        if hasattr(model, "use_training_components"):
            model.use_training_components(info.device.type)
        if cfg.model.sync_bn and info.distributed:
            if info.device.type == "cuda":
                model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
            else:
                self._note("model.sync_bn is ignored on the CPU (SyncBatchNorm needs CUDA)")
        if info.distributed:  # the final layout of the parameters is set: DDP (built in _apply_freeze) comes later
            dist_util.match_gradient_strides(model)
        self.model = model
        self.teacher: Teacher | None = None
        if cfg.stage == 2:
            self.teacher = Teacher(model, cfg.teacher.mode, cfg.teacher.ema_decay, cfg.teacher.copy_every)
            if cfg.teacher.weights:
                from las2.train.build import load_state_strict
                from las2.train.config import expand_path

                path = expand_path(cfg.teacher.weights)
                load_state_strict(self.teacher.model, ckpt_io.read_model_state(path), path)
        self.ema = ModelEma(model, cfg.ema.decay) if cfg.ema.decay > 0 else None
        o = cfg.optim
        self.schedule = OneCycleSchedule(o.lr, cfg.steps, o.pct_start, o.div_factor, o.final_div_factor, o.anneal)
        self.optimizer = torch.optim.AdamW(
            model.parameters(), lr=self.schedule.lr(0), betas=tuple(o.betas), eps=o.eps, weight_decay=o.weight_decay
        )
        amp = cfg.amp
        if amp == "fp16" and info.device.type != "cuda":
            raise InputError("amp=fp16 needs CUDA; use amp=bf16 or amp=none on the CPU")
        amp = resolve_training_amp(amp, info.device.type, warn=info.is_main)
        self.amp = amp  # what the steps run with: cfg.amp, or "none" where bf16 is not native on this CPU
        self.amp_dtype = amp_dtype(amp)
        self.scaler = torch.amp.GradScaler("cuda", enabled=amp == "fp16")
        self.accumulation = cfg.accumulation(info.world_size)
        from las2.train.dataset_specs import build_loader

        self.stream = build_loader(
            cfg, info.rank, info.world_size, train_set=self._train_set, pin_memory=info.device.type == "cuda"
        )
        self.per_device = self.stream.per_device
        self.loss_mode: str | None = None if cfg.loss.type == "auto" else cfg.loss.type
        self._build_val_sets()

    def _note(self, text: str) -> None:
        if self.info.is_main:
            self.log(f"las2 train: {text}")

    # ------------------------------------------------------------------ checkpoints
    def _restore(self, path: Path) -> int:
        ckpt = ckpt_io.load_checkpoint(path)
        info = self.info
        try:
            self.model.load_state_dict(ckpt["model"], strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"{path} does not fit the configured model: {str(exc).splitlines()[0]}") from None
        self.optimizer.load_state_dict(ckpt["optimizer"])
        if ckpt.get("scaler"):
            self.scaler.load_state_dict(ckpt["scaler"])
        if self.teacher is not None:
            if ckpt.get("teacher") is None:
                raise CheckpointError(f"{path} has no stage-2 teacher state")
            self.teacher.load_state_dict(ckpt["teacher"])
        if self.ema is not None:
            if ckpt.get("ema") is not None:
                self.ema.load_state_dict(ckpt["ema"])
            else:
                self.ema = ModelEma(self.model, self.cfg.ema.decay)
                self._note(f"{path} holds no weight average; it starts from the restored weights")
        sched = ckpt.get("scheduler") or {}
        if sched and sched != self.schedule.state_dict():
            self._note(f"keeping the checkpoint's learning-rate schedule {sched} (the config differs)")
            self.schedule = OneCycleSchedule(**sched)
        data = ckpt["data"]
        epoch, offset, old_world = int(data["epoch"]), int(data["offset"]), int(data["world_size"])
        if old_world != info.world_size:
            self._note(f"resuming {old_world}-process data position with {info.world_size} process(es): approximate")
            offset = offset * old_world // info.world_size
        self.stream.set_position(epoch, offset)
        rngs = ckpt.get("rng") or []
        self._rng_restored = len(rngs) == info.world_size
        if self._rng_restored:
            ckpt_io.restore_rng(rngs[info.rank])
        self.loss_mode = ckpt.get("loss_mode") or self.loss_mode
        step = int(ckpt["step"])
        self._note(f"resumed from {path} at step {step}")
        return step

    def _save(self, step: int, periodic: bool) -> Path | None:
        rngs = dist_util.gather_objects(ckpt_io.capture_rng())
        path = None
        if self.info.is_main:
            ckpt = {
                "format": ckpt_io.FORMAT,
                "version": ckpt_io.VERSION,
                "step": step,
                "model": self.model.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "scheduler": self.schedule.state_dict(),
                "scaler": self.scaler.state_dict() if self.scaler.is_enabled() else None,
                "teacher": self.teacher.state_dict() if self.teacher is not None else None,
                "ema": self.ema.state_dict() if self.ema is not None else None,
                "data": {**self.stream.state(), "world_size": self.info.world_size},
                "rng": rngs,
                "loss_mode": self.loss_mode,
                "config": dump_config(self.cfg),
            }
            path = self.out_dir / ckpt_io.LAST
            ckpt_io.save_atomic(ckpt, path)
            if periodic:
                ckpt_io.link_or_copy(path, self.out_dir / f"step-{step:08d}.pt")
                ckpt_io.prune_periodic(self.out_dir, self.cfg.checkpoint.keep)
            meta = {"format": "las2-weights", "model": self.cfg.model.factory or self.cfg.model.name, "step": str(step)}
            ckpt_io.save_weights_atomic(self.model.state_dict(), self.out_dir / ckpt_io.LAST_WEIGHTS, meta)
            if self.ema is not None:
                meta_ema = {**meta, "ema_decay": str(self.ema.decay)}
                ckpt_io.save_weights_atomic(self.ema.state_dict(), self.out_dir / ckpt_io.EMA_WEIGHTS, meta_ema)
        dist_util.barrier()
        return path

    def _truncate_metrics(self, step: int) -> None:
        """Drop ``metrics.jsonl`` records after ``step`` (written before a crash) so the history stays linear."""
        path = self.out_dir / "metrics.jsonl"
        if not self.info.is_main or not path.is_file():
            return
        kept = []
        for line in path.read_text(encoding="utf-8").splitlines():
            with contextlib.suppress(json.JSONDecodeError):
                if int(json.loads(line).get("step", 0)) <= step:
                    kept.append(line)
        with atomic_write(path) as tmp:
            tmp.write_text("".join(f"{k}\n" for k in kept), encoding="utf-8")

    # ------------------------------------------------------------------ model wrapping
    def _frozen_now(self, step: int) -> bool:
        return bool(self.cfg.model.freeze) and step < self.cfg.model.freeze_steps

    def _apply_freeze(self, frozen: bool) -> None:
        if self.cfg.model.freeze:
            set_frozen(self.model, self.cfg.model.freeze, frozen)
        self._frozen = frozen
        self.net: nn.Module = self.model
        if self.info.distributed:  # after _build's memory-format change, so that DDP's buckets take that layout
            from torch.nn.parallel import DistributedDataParallel

            ids = [self.info.device.index] if self.info.device.type == "cuda" else None
            self.net = DistributedDataParallel(self.model, device_ids=ids)

    def _train_mode(self) -> None:
        self.model.train()
        if self.cfg.model.freeze and self._frozen:
            set_frozen(self.model, self.cfg.model.freeze, True)

    # ------------------------------------------------------------------ one step
    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.amp_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.info.device.type, dtype=self.amp_dtype)

    def _to_device(self, batch: dict[str, Any]) -> dict[str, Any]:
        dev = self.info.device
        out = {k: (v.to(dev, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
        if self.cfg.model.channels_last:
            for k in _IMAGE_KEYS:
                if isinstance(out.get(k), torch.Tensor) and out[k].dim() == 4:
                    out[k] = out[k].contiguous(memory_format=torch.channels_last)
        return out

    def _mask(self, batch: dict[str, Any]) -> torch.Tensor:
        gt = batch.get("disparity")
        if gt is None:
            raise InputError(f"stage {self.cfg.stage} needs disparities (ground truth or pseudo-labels) in the data")
        return supervision_mask(gt, batch.get("valid"), self.cfg.data.max_disp)

    def _micro_loss(
        self, batch: dict[str, Any], mask: torch.Tensor, denom: torch.Tensor
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor], ModelOutput]:
        cfg = self.cfg
        stage2 = cfg.stage == 2
        left, right = batch["left"], batch["right"]
        if stage2:
            left_s, right_s = batch.get("left_student", left), batch.get("right_student", right)
        else:
            left_s, right_s = left, right
        with self._autocast():
            out = run_model(self.net, left_s, right_s, features=stage2)
            t_out = None
            if stage2:
                assert self.teacher is not None
                with torch.no_grad():
                    t_out = run_model(self.teacher.model, left, right, features=True)
        if self.loss_mode is None:
            from las2.models.records import is_iterative

            iterative = is_iterative(self.model, default=None)
            self.loss_mode = "sequence" if (iterative or (iterative is None and len(out.predictions) > 2)) else "final"
        clamp = cfg.loss.clamp if cfg.stage == 3 else None
        if cfg.stage == 3 and clamp is None:
            clamp = 10.0
        loss, parts = disparity_loss(
            out.predictions,
            batch["disparity"],
            mask,
            mode=self.loss_mode,
            aux_weight=cfg.loss.aux_weight,
            gamma=cfg.loss.gamma,
            clamp=clamp,
            denom=denom,
        )
        parts = {f"disp_{k}": v for k, v in parts.items()}
        loss = loss + self._unlabeled_terms(batch, out.predictions[0], parts)
        if stage2:
            assert t_out is not None and out.features_left is not None and out.features_right is not None
            lv = cfg.loss.feature_levels
            feat = 0.5 * (
                feature_alignment_loss(out.features_left, t_out.features_left, lv)
                + feature_alignment_loss(out.features_right, t_out.features_right, lv)
            )
            parts["feature"] = feat.detach() / self.accumulation
            loss = cfg.loss.disparity_weight * loss + cfg.loss.feature_weight * feat / self.accumulation
        return loss, parts, out

    def _unlabeled_terms(self, batch: dict[str, Any], disp: torch.Tensor, parts: dict[str, torch.Tensor]) -> Any:
        """``loss.smoothness`` and ``loss.photometric`` terms on the batch's pseudo-labelled samples (0 when off).

        Each is a mean over its micro-batch, divided by the accumulation count, so a step averages it over
        micro-batches (and DDP over processes) like one large batch of equal parts.
        """
        lc = self.cfg.loss
        if not (lc.smoothness or lc.photometric):
            return 0.0
        from las2.train.unlabeled_losses import edge_aware_smoothness, photometric_loss

        metas = batch.get("meta") or [{}] * disp.shape[0]
        real = torch.tensor([float(bool(m.get("pseudo_label"))) for m in metas], device=disp.device)
        total: Any = 0.0
        if lc.smoothness:
            smooth = edge_aware_smoothness(disp, batch["left"], edge_scale=lc.smoothness_edge_scale, weight=real)
            parts["smoothness"] = smooth.detach() / self.accumulation
            total = total + lc.smoothness * smooth / self.accumulation
        if lc.photometric:
            same_colour = [not (m.get("photometric") or {}).get("asymmetric", False) for m in metas]
            w = real * torch.tensor([float(v) for v in same_colour], device=disp.device)
            photo = photometric_loss(disp, batch["left"], batch["right"], ssim_weight=lc.photometric_ssim, weight=w)
            parts["photometric"] = photo.detach() / self.accumulation
            total = total + lc.photometric * photo / self.accumulation
        return total

    def _step(self, step: int) -> dict[str, float]:
        world = self.info.world_size
        micro = [self._to_device(self.stream.next()) for _ in range(self.accumulation)]
        masks = [self._mask(b) for b in micro]
        count = dist_util.all_reduce_sum(sum(m.sum() for m in masks).double().reshape(1))
        denom = (count.clamp(min=1) / world).float().reshape(())
        lr = self.schedule.apply(self.optimizer, step)
        self.optimizer.zero_grad(set_to_none=True)
        ddp = self.net is not self.model
        total = torch.zeros((), device=self.info.device)
        sums: dict[str, torch.Tensor] = {}
        epe = torch.zeros((), device=self.info.device)
        last_out = None
        for i, (batch, mask) in enumerate(zip(micro, masks, strict=True)):
            sync = contextlib.nullcontext() if (not ddp or i == len(micro) - 1) else self.net.no_sync()
            with sync:
                loss, parts, out = self._micro_loss(batch, mask, denom)
                self.scaler.scale(loss).backward()
            total += loss.detach().float()
            for k, v in parts.items():
                sums[k] = sums.get(k, torch.zeros((), device=v.device)) + v.float()
            epe += endpoint_error(out.predictions[0].detach(), batch["disparity"], mask) / len(micro)
            last_out = (batch, out)
        self.scaler.unscale_(self.optimizer)
        params = [p for p in self.model.parameters() if p.grad is not None]
        clip = self.cfg.optim.grad_clip
        grad_norm = torch.nn.utils.clip_grad_norm_(params, clip if clip > 0 else float("inf"))
        skipped = False
        if self.scaler.is_enabled():
            self.scaler.step(self.optimizer)
            self.scaler.update()
        elif torch.isfinite(grad_norm):
            self.optimizer.step()
        else:
            skipped = True
        if self.teacher is not None:
            self.teacher.update(self.model, step + 1)
        if self.ema is not None and not skipped:
            self.ema.update(self.model)
        stats = torch.stack([total, epe, *sums.values()]).reshape(-1)
        stats = dist_util.all_reduce_sum(stats) / world
        keys = ["loss", "epe", *sums.keys()]
        record = {k: float(v) for k, v in zip(keys, stats.tolist(), strict=True)}
        # parts of the disparity loss were each divided by the per-process share of the global count
        record.update(lr=lr, grad_norm=float(grad_norm))
        if skipped:
            record["skipped"] = 1.0
        self._last_batch = last_out
        return record

    # ------------------------------------------------------------------ validation and images
    def _build_val_sets(self) -> None:
        """Open the validation sets up front (main process), so a wrong root fails at start-up."""
        self.val_sets: list[tuple[str, Any, Any]] = []
        if not (self.cfg.val.every and self.cfg.val.datasets and self.info.is_main):
            return
        from las2.train.dataset_specs import build_dataset_from_spec, protocol_for

        for spec in self.cfg.val.datasets:
            label = str(spec.get("label") or spec["name"])
            self.val_sets.append((label, build_dataset_from_spec(spec), protocol_for(spec, self.cfg.data.max_disp)))

    def _validate(self, step: int) -> None:
        if not self.val_sets:
            dist_util.barrier()
            return
        from las2.eval.runner import evaluate
        from las2.inference.matchers import build_matcher

        matcher = build_matcher(self.model, device=str(self.info.device))
        results: dict[str, dict[str, float]] = {}
        try:
            for label, ds, proto in self.val_sets:
                res = evaluate(
                    matcher, ds, proto, model_name="train", progress=False, limit=self.cfg.val.max_samples or None
                )
                results[label] = {k: float(v) for k, v in res.metrics.items()}
        finally:
            self._train_mode()
        self.monitor.validation(step, results)
        dist_util.barrier()

    def _images(self, step: int) -> None:
        if self.monitor.writer is None or self._last_batch is None:
            return
        from las2.eval.visualize import colorize_disparity, colorize_error
        from las2.outputs import colour_range

        batch, out = self._last_batch
        gt = batch["disparity"][0, 0].float().cpu().numpy()
        pred = out.predictions[0][0, 0].detach().float().cpu().numpy()
        mask = self._mask(batch)[0, 0].cpu().numpy()
        lo, hi = colour_range(gt, mask) if mask.any() else colour_range(pred)  # the ground truth's range
        self.monitor.images(
            step,
            {
                "train/left": batch["left"][0].permute(1, 2, 0).clamp(0, 255).byte().cpu().numpy(),
                "train/disparity_pred": colorize_disparity(pred, lo, hi),
                "train/disparity_gt": colorize_disparity(np.where(mask, gt, np.nan), lo, hi),
                "train/error": colorize_error(pred, gt, mask),
            },
        )

    # ------------------------------------------------------------------ main loop
    def _handle_signal(self, signum: int, _frame: Any) -> None:
        if self._signal is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # second Ctrl-C: give up immediately
        self._signal = signum

    def _run(self, info: dist_util.DistInfo) -> TrainResult:
        self.info = info
        cfg = self.cfg
        if cfg.threads > 0:
            torch.set_num_threads(cfg.threads)
        resume_path: Path | None = None
        if self.resume is not None:  # fail before building anything
            resume_path = ckpt_io.find_last(self.out_dir) if str(self.resume) == "auto" else Path(self.resume)
            if resume_path is None or not resume_path.is_file():
                raise CheckpointError(f"cannot resume: {resume_path or self.out_dir / ckpt_io.LAST} does not exist")
        self._build(info)
        start = self._restore(resume_path) if resume_path is not None else 0
        if resume_path is None or not self._rng_restored:
            _seed_process(cfg.seed, info.rank, start)
        stop = cfg.steps if self.max_steps is None else int(self.max_steps)
        if stop > cfg.steps:
            self._note(f"--max-steps {stop} exceeds the schedule (steps={cfg.steps}); stopping at {cfg.steps}")
            stop = cfg.steps
        if info.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "config.yaml").write_text(dump_config(cfg), encoding="utf-8")
            if resume_path is not None:
                self._truncate_metrics(start)
        if start >= stop:
            self._note(f"nothing to do: the checkpoint is at step {start} and --max-steps is {stop}")
            return TrainResult(start, False, resume_path, None, self.out_dir)
        self.monitor = Monitor(
            self.out_dir,
            enabled=info.is_main,
            total_steps=stop,
            start_step=start,
            tensorboard=cfg.log.tensorboard,
            progress=cfg.log.progress,
            log=self.log,
        )
        if info.is_main:
            params = sum(p.numel() for p in self.model.parameters())
            self.log(
                f"las2 train: stage {cfg.stage}, {type(self.model).__name__} ({params / 1e6:.2f} M parameters), "
                f"{info.world_size} process(es) on {info.device}, batch {cfg.batch.total} = {self.per_device}"
                f" × {info.world_size} × {self.accumulation} accumulation, steps {start} → {stop} of {cfg.steps}, "
                + ("fp32" if self.amp == "none" else f"{self.amp} autocast")
            )
        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handlers[sig] = signal.signal(sig, self._handle_signal)
        self._frozen = not self._frozen_now(start)  # force the first application
        self._last_batch = None
        step, last_loss, interrupted, path = start, None, False, None
        t_last, steps_since = time.perf_counter(), 0
        deadline = None if self.max_minutes is None else t_last + 60.0 * self.max_minutes
        out_of_time = False
        try:
            while step < stop:
                frozen = self._frozen_now(step)
                if frozen != self._frozen:
                    self._apply_freeze(frozen)
                    if step > start or frozen:
                        self._note(f"{'freezing' if frozen else 'unfreezing'} {cfg.model.freeze} at step {step}")
                self._train_mode()
                record = self._step(step)
                step += 1
                steps_since += 1
                last_loss = record["loss"]
                if not math.isfinite(last_loss):
                    self._note(f"non-finite loss at step {step}")
                if deadline is not None and step < stop:
                    out_of_time = dist_util.any_flag(time.perf_counter() > deadline, info.device)
                write = step % max(cfg.log.every, 1) == 0 or step == stop or out_of_time
                if write:
                    now = time.perf_counter()
                    record["steps_per_s"] = steps_since / max(now - t_last, 1e-9)
                    t_last, steps_since = now, 0
                self.monitor.step(step, record, write)
                if cfg.log.image_every and step % cfg.log.image_every == 0 and info.is_main:
                    self._images(step)
                if cfg.val.every and step % cfg.val.every == 0:
                    self._validate(step)
                stop_now = dist_util.any_flag(self._signal is not None, info.device)
                periodic = cfg.checkpoint.every > 0 and step % cfg.checkpoint.every == 0
                if periodic or step == stop or stop_now or out_of_time:
                    path = self._save(step, periodic)
                if out_of_time and not stop_now:
                    self.monitor.message(
                        f"las2 train: --max-minutes {self.max_minutes:g} reached; saved {path} at step {step}"
                        " (continue with --resume)"
                    )
                    break
                if stop_now:
                    interrupted = True
                    name = signal.Signals(self._signal).name if self._signal else "signal"
                    self.monitor.message(f"las2 train: {name} received; saved {path} at step {step}, exiting")
                    break
        finally:
            for sig, old in handlers.items():
                signal.signal(sig, old)
            self.monitor.close()
            self.stream.close()
        if info.is_main and not interrupted:
            self.log(
                f"las2 train: done at step {step}; checkpoint {path}, weights {self.out_dir / ckpt_io.LAST_WEIGHTS}"
            )
        return TrainResult(step, interrupted, path, last_loss, self.out_dir, self._signal if interrupted else None)
