"""Where CPU inference time goes: torch.profiler tables for the original and the optimised model.

Batch 1, fp32 (``--precision bf16``: the optimized copy in bf16), random inputs, random weights (or
``--weights``), ``torch.set_num_threads(THREADS)``; one warm-up call, then ``--runs`` profiled calls. Prints
the operators sorted by self CPU time (per call of the model), optionally grouped by input shape.

Usage::

    python benchmarks/cpu_profile.py --model s                      # 384x1248, 2 threads
    python benchmarks/cpu_profile.py --model h --variant optimized --shapes --rows 30
    python benchmarks/cpu_profile.py --model s --variant optimized --precision bf16 \
        --weights las2/assets/las2_s.safetensors
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="s", help="s, m, l or h")
    parser.add_argument("--variant", choices=("original", "optimized", "both"), default="both")
    parser.add_argument("--height", type=int, default=384)
    parser.add_argument("--width", type=int, default=1248)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--rows", type=int, default=20)
    parser.add_argument("--shapes", action="store_true", help="group by input shape")
    parser.add_argument("--precision", choices=("fp32", "bf16"), default="fp32", help="of the optimized variant")
    parser.add_argument("--weights", default=None, help="checkpoint to load (default: random weights)")
    args = parser.parse_args(argv)

    import torch
    from torch.profiler import ProfilerActivity, profile

    import las2
    from las2.deploy.inference import optimize_for_inference

    torch.set_num_threads(args.threads)
    from las2.deploy.precision import emulated_bf16_note

    if note := emulated_bf16_note(args.precision):
        print(note)
    name = args.model if args.model.startswith("las2-") else f"las2-{args.model}"
    model = las2.create_model(name, weights=args.weights)
    left = torch.rand(1, 3, args.height, args.width) * 255
    right = torch.rand(1, 3, args.height, args.width) * 255
    variants = ["original", "optimized"] if args.variant == "both" else [args.variant]
    for variant in variants:
        net = optimize_for_inference(model, precision=args.precision) if variant == "optimized" else model
        with torch.inference_mode():
            net(left, right, test_mode=True)
            with profile(activities=[ProfilerActivity.CPU], record_shapes=args.shapes) as prof:
                for _ in range(args.runs):
                    net(left, right, test_mode=True)
        events = prof.key_averages(group_by_input_shape=args.shapes)
        total_ms = sum(e.self_cpu_time_total for e in events) / 1000.0 / args.runs
        label = f"{variant} {args.precision}" if variant == "optimized" else variant
        print(f"\n## {name} {label}: {total_ms:.0f} ms self CPU per call ({args.threads} threads)")
        print(events.table(sort_by="self_cpu_time_total", row_limit=args.rows, max_name_column_width=40))
    return 0


if __name__ == "__main__":
    sys.exit(main())
