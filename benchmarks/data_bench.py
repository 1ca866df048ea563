"""Data-pipeline benchmarks: file indexing, procedural generator, loader throughput.

Usage::

    .venv/bin/python benchmarks/data_bench.py [--index-files 100000] [--synthetic 10] [--loader 16]
                                              [--train-step] [--json out.json]

Prints one JSON object. Numbers depend on the machine; record the command and the CPU with them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time


def _train_step_seconds(batch: int, height: int, width: int) -> float | None:
    """Seconds of one forward+backward of LAS2-S on CPU (None if the model is unavailable)."""
    try:
        import torch

        import las2

        model = las2.create_model("las2-s")
    except Exception:  # noqa: BLE001 - the comparison is optional
        return None
    model.train()
    x = torch.rand(batch, 3, height, width) * 255
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        out = model(x, x, test_mode=False)
        loss = sum(o.abs().mean() for o in out)
        loss.backward()
        times.append(time.perf_counter() - t0)
    return min(times)


def _crop_384x768(sample: dict, rng) -> dict:
    """The training crop, as the trainer's per-sample transform."""
    from las2.data.augmentation import random_crop

    return random_crop(sample, (384, 768), rng)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--index-files", type=int, default=100_000)
    ap.add_argument("--synthetic", type=int, default=10, help="pairs to render for the generator benchmark")
    ap.add_argument("--loader", type=int, default=16, help="samples per loader measurement (0 = skip)")
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--train-step", action="store_true", help="also time one LAS2-S training step")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()

    from las2.data.readers import build_dataset, write_fake_dataset
    from las2.data.speed import bench_index, bench_loader, bench_synthetic
    from las2.data.synthetic import SyntheticStereoDataset
    from las2.train.batches import KeyedDataset

    res: dict = {"machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()}}
    if args.index_files:
        res["index"] = bench_index(args.index_files)
    if args.synthetic:
        res["synthetic_384x768"] = bench_synthetic(args.synthetic, 384, 768)
    if args.loader:
        n = args.loader + args.batch_size
        syn = SyntheticStereoDataset(n, 384, 768, seed=0)
        res["loader_synthetic_384x768"] = bench_loader(syn, (0, 1, 2), args.loader, args.batch_size)
        with tempfile.TemporaryDirectory() as td:
            write_fake_dataset("sceneflow", td, n, 540, 960, seed=0)
            files = KeyedDataset(build_dataset("sceneflow", td, index_cache=False), _crop_384x768, seed=0)
            res["loader_sceneflow_files_540x960_crop384x768"] = bench_loader(files, (0, 1, 2), args.loader,
                                                                              args.batch_size)  # fmt: skip
    if args.train_step:
        res["las2_s_train_step_s"] = {
            "batch": args.batch_size,
            "seconds": _train_step_seconds(args.batch_size, 384, 768),
        }
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
