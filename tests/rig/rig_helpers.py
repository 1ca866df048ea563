"""Helpers shared by the rig tests (imported by name, like tests/train/train_helpers.py)."""

from __future__ import annotations

from pathlib import Path


def assert_one_line_errors(main, cases: list[tuple[list[str], str]], out: Path, capsys) -> None:
    """Each ``(argv, message)`` of ``las2 predict`` exits 2 with exactly one ``las2: error:`` line containing
    ``message`` and leaves no output file in ``out``."""
    for argv, message in cases:
        rc = main(["predict", *argv, "-o", str(out), "--model", "las2-s", "--weights", "random"])
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if line.startswith("las2: error:")]
        assert rc == 2 and len(lines) == 1 and message in lines[0], (argv, err)
        assert not out.exists() or not any(out.iterdir())
