"""The ``las2`` command-line tool: a thin layer over the Python API.

Sub-commands live in :mod:`las2.commands`; each is registered in ``COMMANDS`` below.
User errors (:class:`las2.errors.Las2Error`) print one line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Module names under las2.commands, in the order `las2 --help` lists them.
COMMANDS: tuple[str, ...] = ("predict", "rectify", "demo", "eval", "bench", "report", "train", "pseudo_label", "export")


def build_parser() -> argparse.ArgumentParser:
    from las2 import __version__

    parser = argparse.ArgumentParser(
        prog="las2",
        description="Efficient zero-shot stereo matching with Lite Any Stereo V2 (LAS2-S/M/L/H).",
    )
    parser.add_argument("--version", action="version", version=f"las2 {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in COMMANDS:
        module = importlib.import_module(f"las2.commands.{module_name}")
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _las2_warnings(default_show):
    """A ``warnings.showwarning`` that prints warnings raised in las2's own code as one ``las2: warning: …`` line
    (no file path, no source line) and hands every other warning to ``default_show``."""
    import os

    package = os.path.dirname(os.path.abspath(__file__)) + os.sep

    def show(message, category, filename, lineno, file=None, line=None):
        if os.path.abspath(filename).startswith(package):
            print(f"las2: warning: {message}", file=sys.stderr)
        else:
            default_show(message, category, filename, lineno, file, line)

    return show


def main(argv: Sequence[str] | None = None) -> int:
    import warnings

    from las2.errors import Las2Error

    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "_run"):
        parser.print_help()
        return 2
    with warnings.catch_warnings():  # restores the warning display on exit
        warnings.showwarning = _las2_warnings(warnings.showwarning)
        try:
            return int(args._run(args) or 0)
        except Las2Error as exc:
            print(f"las2: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("las2: interrupted", file=sys.stderr)
            return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
