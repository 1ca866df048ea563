"""The ``las2`` command-line tool: a thin layer over the Python API.

Sub-commands live in :mod:`las2.commands` (``las2 serve`` in :mod:`las2.serve.command`, the server's own
package); each is registered in ``COMMANDS`` below.
User errors (:class:`las2.errors.Las2Error`) print one line on stderr and exit with status 2. Every Python
warning raised while a command runs, las2's own or a library's (torch, PIL, …), is one ``las2: warning: …``
line on stderr (:func:`_las2_warnings`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import Any

# Module names under las2.commands (or in COMMAND_MODULES), in the order `las2 --help` lists them.
COMMANDS: tuple[str, ...] = (
    "predict",
    "rectify",
    "demo",
    "serve",
    "eval",
    "bench",
    "report",
    "train",
    "pseudo_label",
    "export",
)

COMMAND_MODULES: dict[str, str] = {"serve": "las2.serve.command"}
"""Commands whose module lives outside :mod:`las2.commands`: a front end of its own that builds on the
command modules (the server reuses ``las2 predict``'s option checks), so it sits above them."""


def command_module(module_name: str) -> str:
    """The importable module of a ``COMMANDS`` entry: ``predict`` → ``las2.commands.predict``."""
    return COMMAND_MODULES.get(module_name, f"las2.commands.{module_name}")


def command_name(module_name: str) -> str:
    """The sub-command a module of ``COMMANDS`` defines (its ``NAME``): ``pseudo_label`` → ``pseudo-label``."""
    return module_name.replace("_", "-")


def build_parser(commands: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``las2`` parser with the sub-commands of ``commands`` (module names of ``COMMANDS``; None: all).

    Each sub-command's module is imported here, so a parser for one command imports only that one.
    """
    from las2 import __version__
    from las2.commands.common import HelpFormatter

    parser = argparse.ArgumentParser(
        prog="las2",
        description="Efficient zero-shot stereo matching with Lite Any Stereo V2 (LAS2-S/M/L/H).",
    )
    parser.add_argument("--version", action="version", version=f"las2 {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in COMMANDS if commands is None else commands:
        module = importlib.import_module(command_module(module_name))
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=HelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _commands_for(argv: Sequence[str]) -> list[str] | None:
    """The command modules a parse of ``argv`` needs: the named sub-command's alone, none for a bare
    ``--version``, all (None) otherwise (``--help``, no command, an unknown one)."""
    position = next((i for i, a in enumerate(argv) if not a.startswith("-")), len(argv))
    before = set(argv[:position])  # the options given to `las2` itself
    if {"-h", "--help"} & before:
        return None
    by_name = {command_name(m): m for m in COMMANDS}
    if position < len(argv) and argv[position] in by_name:
        return [by_name[argv[position]]]
    return [] if "--version" in before else None


def _first_line(message: Any) -> str:
    """The first non-empty line of a warning message (library warnings often add a second line of advice)."""
    lines = [line.strip() for line in str(message).splitlines() if line.strip()]
    return lines[0] if lines else type(message).__name__


def _las2_warnings(default_show: Callable[..., None] | None = None) -> Callable[..., None]:
    """A ``warnings.showwarning`` that prints every warning as one ``las2: warning: …`` line on stderr.

    las2's own warnings are printed as their text (no file path, no source line). A library's warning (torch,
    PIL, …) is printed as its first line, prefixed by the library, e.g. ``las2: warning: torch: …``, and each
    such text once per command; a library's deprecation notices (``DeprecationWarning``, ``FutureWarning``,
    ``PendingDeprecationWarning``) are about the library's own API, not the user's run, and print nothing.
    ``default_show`` is unused and kept for callers that pass the previous hook.
    """
    import os

    package = os.path.dirname(os.path.abspath(__file__)) + os.sep
    shown: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None):
        path = os.path.abspath(filename)
        if path.startswith(package):
            text = _first_line(message)
        else:
            if issubclass(category, (DeprecationWarning, FutureWarning, PendingDeprecationWarning)):
                return
            text = f"{_library_of(path)}: {_first_line(message)}"
            if text in shown:
                return
            shown.add(text)
        print(f"las2: warning: {text}", file=sys.stderr)

    return show


def _library_of(path: str) -> str:
    """The top-level package a source file belongs to (``…/site-packages/torch/serialization.py`` → ``torch``),
    or ``python`` for the standard library and unknown places."""
    import os

    parts = path.split(os.sep)
    for marker in ("site-packages", "dist-packages"):
        if marker in parts[:-1]:
            name = parts[parts.index(marker) + 1]
            return name[:-3] if name.endswith(".py") else name
    return "python"


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``las2`` command; returns the exit status.

    ``argv`` None (the console script, ``python -m las2.cli``) reads ``sys.argv`` and marks the process's
    objects as permanent for the garbage collector before returning (``gc.freeze``): the interpreter then exits
    without a last collection over torch's many modules.
    """
    import warnings

    from las2.errors import Las2Error

    as_process = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_commands_for(argv))
    args = parser.parse_args(argv)
    if not hasattr(args, "_run"):
        parser.print_help()
        return 2
    try:
        with warnings.catch_warnings():  # restores the warning display on exit
            warnings.showwarning = _las2_warnings()
            try:
                return int(args._run(args) or 0)
            except Las2Error as exc:
                print(f"las2: error: {exc}", file=sys.stderr)
                return 2
            except KeyboardInterrupt:
                print("las2: interrupted", file=sys.stderr)
                return 130
    finally:
        if as_process:
            import gc

            gc.freeze()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
