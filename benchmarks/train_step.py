"""Cost of one LAS2 training step on this machine, split into data, forward, backward and optimiser time.

Times full optimiser steps of the real trainer components (model in training mode, smooth-L1 on the final
disparity, AdamW, gradient clipping) on random 0..255 inputs, after warm-up steps. Variants are measured
interleaved, round by round, so that they share one time window on a machine whose speed drifts.

Usage::

    python benchmarks/train_step.py                                 # S, batch 4, 192x384, bf16 vs fp32
    python benchmarks/train_step.py --variants bf16 bf16_cl --crop 256 512
    python benchmarks/train_step.py --profile bf16 --rows 25        # torch.profiler table by module/op
    LAS2_DATA=../shared/data python benchmarks/train_step.py --data las2:default-s-continue  # data time
    LAS2_DATA=../shared/data python benchmarks/train_step.py --end-to-end las2:default-s-continue --workers 0 1

Variants: ``fp32``; ``bf16`` (CPU autocast); ``bf16_cl`` (bf16 + channels-last inputs and weights, what
``model.channels_last: true`` trains with); ``bf16_cl_compile`` (also ``torch.compile`` of the model); a ``before_``
prefix (``before_bf16``) differentiates the cost volume with plain autograd and runs the strips directly, as
training did before :class:`las2.models.cost_volume._CorrelationFunction`; a ``direct`` part
(``bf16_cl_direct``) runs the aggregation's 1×k strip convolutions as they are instead of transposed
(``use_training_components``).
Prints one JSON object: per variant the median seconds of data-free step parts and samples per hour.
``--end-to-end PRESET`` instead runs ``las2 train PRESET`` itself (the real trainer with its data loader, in a
temporary folder, no checkpoints or images) for ``--train-steps`` steps per ``--workers`` setting and reports
the wall-clock steps per second after ``--skip`` steps: what a training run actually gets, data included.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time


def _build(name: str, variant: str):
    import torch

    import las2

    model = las2.create_model(name)
    model.train()
    parts = variant.split("_")
    if "before" in parts:  # the step as it was: autograd through the cost volume, NCHW
        model.correlation_backward = "autograd"
    if "direct" not in parts and "before" not in parts:  # what the trainer runs (transposed strips on the CPU)
        model.use_training_components("cpu")
    if "cl" in parts:
        model = model.to(memory_format=torch.channels_last)
    runner = model
    if "compile" in parts:
        runner = torch.compile(model)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-5)
    return model, runner, opt


def _step(model, runner, opt, left, right, gt, variant: str) -> dict[str, float]:
    import torch
    import torch.nn.functional as F

    amp = "bf16" in variant.split("_")
    t0 = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
        preds = runner(left, right, test_mode=False)
    pred = preds[0].float()
    mask = (gt > 0) & (gt < 192)
    loss = F.smooth_l1_loss(pred[mask], gt[mask])
    t1 = time.perf_counter()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    t2 = time.perf_counter()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    opt.step()
    t3 = time.perf_counter()
    return {"forward": t1 - t0, "backward": t2 - t1, "optimizer": t3 - t2, "step": t3 - t0}


def _data_seconds(preset: str, batches: int) -> dict[str, object]:
    """Median seconds per batch of the preset's data pipeline (reading or rendering, augmentation, collation)."""

    from las2.train.config import load_config
    from las2.train.dataset_specs import build_loader

    cfg = load_config(preset, ["data.num_workers=0"])  # the trainer's batches, made in this process
    stream = build_loader(cfg)
    times = []
    for _ in range(batches):
        t0 = time.perf_counter()
        stream.next()
        times.append(time.perf_counter() - t0)
    stream.close()
    per_device = cfg.per_device(1)
    return {"preset": preset, "batch": per_device, "seconds_per_batch": round(statistics.median(times), 4)}


def _end_to_end(preset: str, steps: int, skip: int, workers: int, overrides: list[str]) -> dict[str, object]:
    """Steps per second of the real trainer on ``preset`` with ``workers`` loader processes (after ``skip``)."""
    import tempfile
    from pathlib import Path

    from las2.train.config import load_config
    from las2.train.trainer import Trainer

    every = 10
    quiet = [f"log.every={every}", "log.progress=false", "log.tensorboard=false", "log.image_every=0"]
    cfg = load_config(preset, [*quiet, "checkpoint.every=0", "val.every=0", f"data.num_workers={workers}", *overrides])
    with tempfile.TemporaryDirectory() as out:
        Trainer(cfg, out, max_steps=steps, log=lambda _: None).run()
        lines = (Path(out) / "metrics.jsonl").read_text(encoding="utf-8").splitlines()
    windows = [json.loads(line) for line in lines if "steps_per_s" in line]
    timed = [r for r in windows if r["step"] > skip]
    if not timed:
        raise SystemExit(f"--train-steps {steps} leaves no window after --skip {skip}")
    seconds = sum(every / r["steps_per_s"] for r in timed)
    rate = every * len(timed) / seconds
    return {
        "workers": workers,
        "steps_timed": every * len(timed),
        "steps_per_s": round(rate, 3),
        "seconds_per_step": round(1.0 / rate, 3),
        "samples_per_hour": round(rate * cfg.batch.total * 3600.0),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="las2-s")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--crop", type=int, nargs=2, default=(192, 384), metavar=("H", "W"))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--variants", nargs="+", default=["before_bf16", "bf16", "bf16_cl"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=3, help="timed steps per variant and round")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--profile", default=None, help="profile this variant instead of timing")
    parser.add_argument(
        "--data",
        default=None,
        metavar="PRESET",
        help="instead: seconds to build one batch of this training preset in one process (set LAS2_DATA)",
    )
    parser.add_argument(
        "--end-to-end", default=None, metavar="PRESET", help="instead: steps/s of `las2 train PRESET` (set LAS2_DATA)"
    )
    parser.add_argument("--workers", type=int, nargs="+", default=[1], help="--end-to-end: loader processes")
    parser.add_argument("--train-steps", type=int, default=110, help="--end-to-end: steps per run")
    parser.add_argument("--skip", type=int, default=40, help="--end-to-end: steps not timed (warm-up, caches)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="--end-to-end: overrides")
    parser.add_argument("--rows", type=int, default=25)
    args = parser.parse_args(argv)

    if args.end_to_end:
        runs = [_end_to_end(args.end_to_end, args.train_steps, args.skip, n, args.set) for n in args.workers]
        import torch

        from las2.eval.latency import cpu_name

        report = {"preset": args.end_to_end, "torch": torch.__version__, "cpu": cpu_name(), "runs": runs}
        print(json.dumps(report, indent=2))
        return 0

    import torch

    from las2.deploy.precision import emulated_bf16_note
    from las2.eval.latency import cpu_name

    if any("bf16" in v for v in [*args.variants, args.profile or ""]) and (note := emulated_bf16_note()):
        print(note, file=sys.stderr)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    h, w = args.crop
    left = torch.rand(args.batch, 3, h, w) * 255
    right = torch.roll(left, -8, dims=3)
    gt = torch.full((args.batch, 1, h, w), 8.0)

    def inputs(variant: str):
        if "cl" in variant.split("_"):
            return left.contiguous(memory_format=torch.channels_last), right.contiguous(
                memory_format=torch.channels_last
            )
        return left, right

    if args.data:
        print(json.dumps(_data_seconds(args.data, args.rounds * args.steps), indent=2))
        return 0

    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        model, runner, opt = _build(args.model, args.profile)
        li, ri = inputs(args.profile)
        for _ in range(args.warmup):
            _step(model, runner, opt, li, ri, gt, args.profile)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(args.steps):
                _step(model, runner, opt, li, ri, gt, args.profile)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows))
        return 0

    built = {v: _build(args.model, v) for v in args.variants}
    for v, (model, runner, opt) in built.items():
        li, ri = inputs(v)
        for _ in range(args.warmup):
            _step(model, runner, opt, li, ri, gt, v)
    times: dict[str, list[dict[str, float]]] = {v: [] for v in args.variants}
    for _ in range(args.rounds):
        for v, (model, runner, opt) in built.items():
            li, ri = inputs(v)
            for _ in range(args.steps):
                times[v].append(_step(model, runner, opt, li, ri, gt, v))
    report = {
        "model": args.model,
        "batch": args.batch,
        "crop": [h, w],
        "threads": args.threads,
        "torch": torch.__version__,
        "cpu": cpu_name(),
        "variants": {},
    }
    for v, rows in times.items():
        med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
        med["samples_per_hour"] = args.batch * 3600.0 / med["step"]
        report["variants"][v] = {k: round(x, 4) for k, x in med.items()}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
