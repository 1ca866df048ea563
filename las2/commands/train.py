"""``las2 train CONFIG.yaml [key=value ...]``: run one stage of the LAS2 training recipe."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "train"
HELP = "train a model with the LAS2 three-stage recipe (packaged presets: las2:NAME)"
DESCRIPTION = """\
Train one stage of the LAS2 recipe from a YAML preset. CONFIG is a preset shipped with las2, named
las2:NAME (las2:stage1-{s,m,l,h}, las2:stage2-*, las2:stage3-*, CPU presets such as las2:cpu-smoke; an
unknown name lists them all), or the path of your own YAML file (which may say `base: las2:stage1-m`).
Settings can be overridden with key=value pairs right after CONFIG (or with --set key=value anywhere), e.g.

  las2 train las2:stage1-m data.train.0.root=/data/SceneFlow batch.per_device=8 --out runs/s1-m
  las2 train las2:cpu-smoke --out runs/smoke --max-steps 10
  las2 train las2:cpu-smoke --out runs/smoke --max-steps 20 --resume

Multi-GPU / multi-node: torchrun --nproc_per_node 8 -m las2.cli train CONFIG --out DIR
(batch.total = batch.per_device × processes × gradient accumulation).

The run folder receives last.pt (full training state, resumable), step-NNNNNNNN.pt (periodic),
last.safetensors (weights for las2.create_model / --weights), metrics.jsonl, config.yaml and TensorBoard
events (pip install 'las2[train]'). Ctrl-C or SIGTERM saves last.pt and exits (status 130 / 143).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="packaged preset las2:NAME (e.g. las2:stage1-m) or a YAML file")
    parser.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="config overrides right after CONFIG, e.g. optim.lr=1e-4"
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", dest="set_overrides",
        help="a config override that may appear anywhere (repeatable)",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, default=None, help="run folder (default: runs/<preset or file name>)")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after this many steps (default: steps)")
    parser.add_argument(
        "--max-minutes",
        type=float,
        default=None,
        help="stop after the step that passes this much wall time, saving a resumable last.pt",
    )
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--resume-from", type=Path, default=None, metavar="CKPT", help="continue from CKPT")
    parser.add_argument("--device", default=None, help="override the config's device (auto, cpu, cuda)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config and exit")


def run(args: argparse.Namespace) -> int:
    import signal

    from las2.train.config import config_name, dump_config, load_config

    overrides = [*args.overrides, *args.set_overrides]
    if args.device:
        overrides.append(f"device={args.device}")
    cfg = load_config(args.config, overrides)
    if args.print_config:
        print(dump_config(cfg), end="")
        return 0
    from las2.errors import InputError
    from las2.train.trainer import Trainer

    if args.max_steps is not None and args.max_steps < 1:
        raise InputError("--max-steps must be at least 1")
    if args.max_minutes is not None and not 0 < args.max_minutes <= 60 * 24 * 365:
        raise InputError("--max-minutes must be a positive number of minutes")
    out = args.out if args.out is not None else Path("runs") / config_name(args.config)
    resume = args.resume_from if args.resume_from is not None else ("auto" if args.resume else None)
    result = Trainer(cfg, out, max_steps=args.max_steps, max_minutes=args.max_minutes, resume=resume).run()
    if result.interrupted:
        return 128 + int(result.signal or signal.SIGINT)
    return 0
