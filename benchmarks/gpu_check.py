"""One GPU check of las2, step by step; ``benchmarks/gpu_check.sh OUT`` runs every step and merges the report.

Steps (each writes ``OUT/<step>.json``; ``report`` merges them into ``OUT/gpu_check.json``):

- ``latency``: CUDA latency of LAS2-S/M/L/H at 384×1248, batch 1, fp32 / fp16 autocast / bf16 autocast, eager and
  ``torch.compile`` (``las2.eval.latency.measure_latency``: CUDA events around each forward, synchronised);
- ``train``: a few AMP (bf16 autocast) training steps of LAS2-S on rendered synthetic pairs, losses checked finite;
- ``nccl``: run under ``torchrun --nproc_per_node 1``: joins the NCCL process group through
  ``las2.train.distributed.setup`` and checks an all-reduce;
- ``eval``: ``las2 eval`` of the shipped LAS2-S on the real-mix samples on CUDA and on the CPU, EPE and bad-2
  compared (|ΔEPE| ≤ 1e-2 px);
- ``report``: merges the step files (a missing step is reported as missing, with the reason its file gives).

Every step also runs on the CPU with ``--device cpu`` and small sizes (that is how the tests exercise it);
timings are only meaningful on the GPU.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

MODELS = ("las2-s", "las2-m", "las2-l", "las2-h")
AMPS = ("none", "fp16", "bf16")


def write_json(out: Path, name: str, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus a timestamp) to ``out/name.json`` atomically; returns the path."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({**payload, "written_at": time.strftime("%Y-%m-%dT%H:%M:%S")}, indent=2) + "\n")
    tmp.replace(path)
    return path


def step_latency(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    from las2.eval.latency import measure_latency

    rows = []
    for model in args.models:
        for compile_ in (True,) if args.compile_only else (False, True) if args.compile else (False,):
            for amp in args.amps:
                if amp == "fp16" and args.device == "cpu":
                    continue
                row: dict[str, Any] = {"model": model, "amp": amp, "compile": compile_}
                try:
                    r = measure_latency(
                        model,
                        height=args.height,
                        width=args.width,
                        device=args.device,
                        warmup=args.warmup,
                        runs=args.runs,
                        amp_dtype=None if amp == "none" else amp,
                        compile=compile_,
                    )
                    row.update(latency_ms=r["latency_ms"], fps=r["fps"], timing=r["timing"])
                    row["peak_memory_mb"] = r.get("peak_memory_mb", r.get("peak_rss_mb"))
                    row["device_name"] = r["device_name"]
                except Exception as exc:  # one failing setting must not hide the others
                    row["error"] = f"{type(exc).__name__}: {exc}"[:500]
                rows.append(row)
                print(json.dumps(row), flush=True)
                partial = {"height": args.height, "width": args.width, "device": args.device, "rows": rows}
                write_json(Path(args.out), args.name, {**partial, "partial": True})  # survives a timeout
                if args.device.startswith("cuda"):
                    torch.cuda.empty_cache()
    return {"height": args.height, "width": args.width, "device": args.device, "rows": rows}


def step_train(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    import las2
    from las2.data.synthetic import render_pair
    from las2.train.losses import disparity_loss, supervision_mask

    torch.manual_seed(0)
    device = torch.device(args.device)
    model = las2.create_model("las2-s").to(device).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-4)
    amp = None if args.amp == "none" else {"bf16": torch.bfloat16, "fp16": torch.float16}[args.amp]
    scaler = torch.amp.GradScaler(device.type, enabled=args.amp == "fp16")
    samples = [render_pair(seed, args.height, args.width) for seed in range(args.batch)]

    def stack(key: str) -> torch.Tensor:
        arrays = [torch.from_numpy(s[key]) for s in samples]
        if key in ("left", "right"):
            return torch.stack(arrays).permute(0, 3, 1, 2).float().to(device)
        return torch.stack(arrays)[:, None].to(device)

    left, right, gt, valid = stack("left"), stack("right"), stack("disparity").float(), stack("valid")
    losses = []
    start = time.perf_counter()
    for _ in range(args.steps):
        optimizer.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=amp, enabled=amp is not None):
            preds = model(left, right)
            loss, _ = disparity_loss(preds, gt, supervision_mask(gt, valid), aux_weight=0.3)
        scaler.scale(loss).backward()
        scaler.step(optimizer)
        scaler.update()
        losses.append(float(loss.detach()))
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    elapsed = time.perf_counter() - start
    finite = all(math.isfinite(v) for v in losses)
    return {"ok": finite, "losses": losses, "amp": args.amp, "steps": args.steps, "seconds": elapsed}


def step_nccl(args: argparse.Namespace) -> dict[str, Any]:
    import torch
    import torch.distributed as dist

    from las2.train import distributed as dist_util

    if "RANK" not in os.environ:
        raise SystemExit("run this step under torchrun (e.g. torchrun --nproc_per_node 1 ...)")
    os.environ.setdefault("WORLD_SIZE", "1")
    info = dist_util.setup(args.device)
    if not dist.is_initialized():  # setup() joins only for world_size > 1: join explicitly for one process
        backend = "nccl" if info.device.type == "cuda" else "gloo"
        if info.device.type == "cuda":
            torch.cuda.set_device(info.device)
        dist.init_process_group(backend=backend)
    value = torch.full((4,), float(info.rank + 1), device=info.device)
    dist.all_reduce(value)
    expected = float(sum(range(1, info.world_size + 1)))
    result = {
        "ok": bool(torch.allclose(value.cpu(), torch.full((4,), expected))),
        "backend": dist.get_backend(),
        "world_size": info.world_size,
        "device": str(info.device),
    }
    dist.destroy_process_group()
    return result


def _eval(device: str, root: Path, out: Path, limit: int | None) -> dict[str, Any]:
    save = out / f"eval_{device.replace(':', '_')}"
    cmd = [sys.executable, "-m", "las2.cli", "eval", "--dataset", "real-mix", "--root", str(root), "--model"]
    cmd += ["las2-s", "--device", device, "--no-progress", "--save-dir", str(save)]
    if limit:
        cmd += ["--limit", str(limit)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"las2 eval on {device} failed: {proc.stderr.strip()[-500:]}")
    return json.loads((save / "results.json").read_text())


def compare_eval(cpu: dict[str, Any], cuda: dict[str, Any], tolerance: float = 1e-2) -> dict[str, Any]:
    """EPE / bad-2 of the CUDA and CPU ``las2 eval`` documents, and whether |ΔEPE| ≤ ``tolerance`` px."""
    a, b = cpu["metrics"], cuda["metrics"]
    d_epe = abs(a["epe"] - b["epe"])
    return {
        "cpu": {"epe": a["epe"], "bad2.0": a["bad2.0"]},
        "cuda": {"epe": b["epe"], "bad2.0": b["bad2.0"]},
        "abs_diff_epe": d_epe,
        "abs_diff_bad2": abs(a["bad2.0"] - b["bad2.0"]),
        "tolerance_px": tolerance,
        "ok": d_epe <= tolerance,
    }


def step_eval(args: argparse.Namespace) -> dict[str, Any]:
    root = Path(args.data)
    if not root.is_dir():
        return {"ok": None, "skipped": f"no real-mix data at {root} (give --data; ../shared does not travel)"}
    cpu = _eval("cpu", root, Path(args.out), args.limit)
    cuda = _eval(args.device, root, Path(args.out), args.limit)
    return compare_eval(cpu, cuda)


def step_report(args: argparse.Namespace) -> dict[str, Any]:
    out = Path(args.out)
    report: dict[str, Any] = {"steps": {}}
    for name in ("environment", "latency", "latency_compile", "train", "nccl", "eval"):
        path = out / f"{name}.json"
        if path.is_file():
            report["steps"][name] = json.loads(path.read_text())
        else:
            report["steps"][name] = {"ok": False, "missing": f"{path.name} was not written (see the step's log)"}
    oks = [s.get("ok") for n, s in report["steps"].items() if not n.startswith(("environment", "latency"))]
    report["ok"] = all(v is not False for v in oks)
    return report


def step_environment(args: argparse.Namespace) -> dict[str, Any]:
    import torch

    import las2

    info: dict[str, Any] = {
        "torch": torch.__version__,
        "las2": las2.__version__,
        "cuda_available": torch.cuda.is_available(),
        "python": sys.version.split()[0],
    }
    if torch.cuda.is_available():
        info.update(gpu=torch.cuda.get_device_name(0), cuda=torch.version.cuda, cudnn=torch.backends.cudnn.version())
    info["ok"] = bool(torch.cuda.is_available()) or args.device == "cpu"
    return info


STEPS = {
    "environment": step_environment,
    "latency": step_latency,
    "train": step_train,
    "nccl": step_nccl,
    "eval": step_eval,
    "report": step_report,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("step", choices=sorted(STEPS))
    parser.add_argument("--out", required=True, help="output folder for the step's JSON")
    parser.add_argument("--device", default="cuda", help="cuda (default) or cpu (to try the steps without a GPU)")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    parser.add_argument("--amps", nargs="+", default=list(AMPS), choices=AMPS)
    parser.add_argument("--compile", action="store_true", help="latency: also time torch.compile")
    parser.add_argument("--compile-only", action="store_true", help="latency: time torch.compile only")
    parser.add_argument("--name", default=None, help="file name of the step's JSON (default: the step)")
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=1248)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--steps", type=int, default=5, help="train: optimizer steps")
    parser.add_argument("--batch", type=int, default=2, help="train: batch size")
    parser.add_argument("--amp", default="bf16", choices=AMPS, help="train: autocast dtype")
    parser.add_argument("--data", default="../shared/data", help="eval: folder holding MiddEval3/ETH3D/KITTI2015")
    parser.add_argument("--limit", type=int, default=None, help="eval: at most N images")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    name = args.step
    args.name = args.name or name
    if name == "nccl" and int(os.environ.get("RANK", "0")) != 0:
        STEPS[name](args)
        return 0
    try:
        payload = STEPS[name](args)
    except SystemExit:
        raise
    except Exception as exc:
        payload = {"ok": False, "error": f"{type(exc).__name__}: {exc}"[:2000]}
    path = write_json(Path(args.out), "gpu_check" if name == "report" else args.name, payload)
    print(f"{name}: ok={payload.get('ok')} -> {path}", flush=True)
    return 0 if payload.get("ok") is not False else 1


if __name__ == "__main__":
    sys.exit(main())
