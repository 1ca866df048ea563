"""``las2 report``: accuracy-vs-latency figure and combined table from eval and bench JSON files."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "report"
HELP = "draw accuracy against latency (like the paper's Fig. 1) from eval and bench JSON files"
DESCRIPTION = """\
Reads results.json files written by `las2 eval` and JSON files written by `las2 bench --json`, matches
them by model name and draws, per benchmark, the headline error (lower is better) against latency.
Evaluated models that no bench file names (e.g. sgbm) are drawn as dashed lines marked "no latency".
Also writes the combined markdown table of all eval files in the paper's layout (--table).
Needs matplotlib for the figure (pip install 'las2[report]').
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, help="eval results.json and bench JSON files")
    parser.add_argument("--out", type=Path, default=Path("accuracy_latency.png"), help="figure path (.png/.pdf)")
    parser.add_argument("--table", type=Path, default=None, help="also write the combined markdown table here")
    parser.add_argument(
        "--latency", choices=("median", "mean", "p90", "min"), default="median", help="latency statistic"
    )
    parser.add_argument("--linear", action="store_true", help="linear latency axis (default log)")


def run(args: argparse.Namespace) -> int:
    import json

    from las2.errors import InputError
    from las2.eval.plot import plot_accuracy_latency, points_without_latency, split_records
    from las2.eval.result_files import markdown_tables

    docs = []
    for path in args.files:
        try:
            docs.append(json.loads(path.read_text()))
        except FileNotFoundError:
            raise InputError(f"no such file: {path}") from None
        except json.JSONDecodeError as exc:
            raise InputError(f"{path} is not valid JSON: {exc}") from None
        except OSError as exc:
            raise InputError(f"cannot read {path}: {exc}") from None
        if not isinstance(docs[-1], dict):
            raise InputError(f"{path} is not an eval or bench JSON file")
    evals, benches = split_records(docs)
    if evals:
        table = markdown_tables(evals)
        print(table)
        if args.table:
            args.table.parent.mkdir(parents=True, exist_ok=True)
            args.table.write_text(table + "\n")
            print(f"wrote {args.table}")
    if not evals or not benches:
        raise InputError("the figure needs at least one eval results.json and one bench JSON file")
    out = plot_accuracy_latency(evals, benches, args.out, latency_key=args.latency, log_x=not args.linear)
    untimed = sorted({p["model"] for pts in points_without_latency(evals, benches).values() for p in pts})
    if untimed:
        print(f"no latency (no bench entry), drawn as dashed lines: {', '.join(untimed)}")
    print(f"wrote {out}")
    return 0
