"""The documentation's code blocks run.

- Every ```python block of README.md, docs/*.md and las2/configs/README.md runs, in a fresh interpreter, in a
  folder that holds what a user would have: ``left.png``/``right.png`` (a crop of scikit-image's Motorcycle
  pair) and ``LAS2_{S,M,L,H}.pth`` (random-weights checkpoints standing in for the authors' files). A block whose
  first line is ``# needs: <reason>`` says what it needs beyond las2 and a pair. When every file the reason names
  (``LAS2_M.pth``, ``las2_s.onnx``, ...) is in that folder (a stand-in, or written by an earlier block of the same
  page), the block runs; otherwise (a download, a GPU, a rig) it is skipped with that reason, and there are few of
  those.
- Every ``las2 ...`` command line (also ``torchrun ... -m las2.cli ...``) of a ```bash block is parsed with the
  real CLI parser, so a misspelt sub-command, option or choice fails here. Other lines (``python -m``, scripts)
  are checked for existence of the module or file they name.
- The README's set-up commands are the ones CI runs.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), REPO / "las2" / "configs" / "README.md"]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.M | re.S)
NEEDS = re.compile(r"^#\s*needs:\s*(.+)$")


def code_blocks(path: Path, language: str) -> list[tuple[int, str]]:
    """(line number, code) of every fenced block of ``language`` in a markdown file."""
    text = path.read_text()
    return [
        (text.count("\n", 0, m.start()) + 1, m.group(2)) for m in FENCE.finditer(text) if m.group(1).lower() == language
    ]


def _id(path: Path, line: int) -> str:
    return f"{path.relative_to(REPO)}:{line}"


PYTHON = [(p, line, code) for p in DOCS for line, code in code_blocks(p, "python")]
BASH = [(p, line, code) for p in DOCS for line, code in code_blocks(p, "bash")]


FIXTURE_FILES = {"left.png", "right.png", *(f"LAS2_{v}.pth" for v in "SMLH")}
NEEDED_FILE = re.compile(r"[\w.-]+\.(?:pth|onnx|safetensors|yaml|json|png|mp4)\b")


def needed_files(code: str) -> list[str] | None:
    """The files a block's ``# needs:`` line names, ``[]`` for a reason that names none, None without the line."""
    m = NEEDS.match(code.splitlines()[0])
    return NEEDED_FILE.findall(m.group(1)) if m else None


def runs_here(path: Path, code: str) -> bool:
    """Whether a ``# needs:`` block can run with the docs test's folder: every file it names is a stand-in of
    the folder or appears in an earlier python block of the same page (which writes it there first)."""
    files = needed_files(code)
    if not files:
        return files is None
    earlier = "".join(c for p, _, c in PYTHON[: [c for _, _, c in PYTHON].index(code)] if p == path)
    return all(name in FIXTURE_FILES or name in earlier for name in files)


def test_docs_have_code_blocks():
    assert len(PYTHON) >= 4 and len(BASH) >= 6
    skipped = [code for path, _, code in PYTHON if not runs_here(path, code)]
    assert len(skipped) <= 2, "keep the blocks that cannot run here few"
    readme = [code for path, _, code in PYTHON if path.name == "README.md" and path.parent == REPO]
    quick = readme[0]
    assert needed_files(quick) is None and "StereoMatcher()" in quick, "the Quick start starts with the shipped model"
    for code in readme:  # the authors' weights are labelled wherever a README block uses them
        named = set(re.findall(r"LAS2_[SMLH]\.pth", code))
        assert named <= set(needed_files(code) or []), f"label the block that needs {sorted(named)}"


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory) -> Path:
    """What a user of the docs has at hand: a stereo pair and the authors' checkpoint files (random stand-ins)."""
    import numpy as np
    import torch
    from PIL import Image
    from skimage.data import stereo_motorcycle

    import las2

    folder = tmp_path_factory.mktemp("user")
    left, right, _ = stereo_motorcycle()
    top, lft = 150, 200  # a 112×200 crop keeps every block fast
    for name, image in (("left.png", left), ("right.png", right)):
        Image.fromarray(np.ascontiguousarray(image[top : top + 112, lft : lft + 200])).save(folder / name)
    torch.manual_seed(0)
    for variant in "smlh":
        model = las2.create_model(f"las2-{variant}", weights=None)
        torch.save(model.state_dict(), folder / f"LAS2_{variant.upper()}.pth")
    return folder


@pytest.mark.slow
@pytest.mark.parametrize("path, line, code", PYTHON, ids=[_id(p, n) for p, n, _ in PYTHON])
def test_python_block_runs(path, line, code, user_folder):
    if not runs_here(path, code) or any(not (user_folder / f).is_file() for f in needed_files(code) or []):
        pytest.skip(f"{_id(path, line)} needs {NEEDS.match(code.splitlines()[0]).group(1)}")
    if "onnx" in code:
        pytest.importorskip("onnxruntime", reason="the block uses onnxruntime (extra las2[onnx])")
    env = {**os.environ, "OMP_NUM_THREADS": "2", "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=user_folder, capture_output=True, text=True, timeout=300, env=env
    )
    assert proc.returncode == 0, f"{_id(path, line)} failed:\n{proc.stderr[-3000:]}"


def _command_lines(code: str) -> list[str]:
    """Logical lines of a bash block: backslash continuations joined, comments and blank lines dropped."""
    lines, current = [], ""
    for raw in code.splitlines():
        text = raw.rstrip()
        if text.endswith("\\"):
            current += text[:-1] + " "
            continue
        current += text
        if current.strip() and not current.strip().startswith("#"):
            lines.append(current.strip())
        current = ""
    return lines


def _las2_argv(words: list[str]) -> list[str] | None:
    """The arguments after ``las2`` (or ``-m las2.cli``) in a command, ``None`` when it is not a las2 command."""
    while words and re.match(r"^[A-Z_][A-Z0-9_]*=", words[0]):  # LAS2_DATA=... las2 ...
        words = words[1:]
    if not words:
        return None
    if Path(words[0]).name == "las2":
        return words[1:]
    if "las2.cli" in words and words[words.index("las2.cli") - 1] == "-m":
        return words[words.index("las2.cli") + 1 :]
    return None


def _split(command: str) -> list[list[str]]:
    """Simple commands of one line, split at ``&&``, ``;`` and ``|``."""
    words = shlex.split(command, comments=True)
    out, current = [], []
    for word in words:
        if word in ("&&", ";", "|", "||"):
            out.append(current)
            current = []
        else:
            current.append(word)
    return [c for c in [*out, current] if c]


@pytest.mark.parametrize("path, line, code", BASH, ids=[_id(p, n) for p, n, _ in BASH])
def test_bash_block_commands_parse(path, line, code, capsys):
    from las2.cli import build_parser

    parser = build_parser()
    checked = 0
    for command in _command_lines(code):
        for words in _split(command):
            argv = _las2_argv(words)
            if argv is not None:
                try:
                    args = parser.parse_args(argv)
                except SystemExit:
                    pytest.fail(f"{_id(path, line)}: `{' '.join(words)}` does not parse: {capsys.readouterr().err}")
                assert hasattr(args, "_run"), f"{_id(path, line)}: `{' '.join(words)}` names no sub-command"
                checked += 1
            elif words[0] in ("python", "python3") and len(words) > 2 and words[1] == "-m":
                import importlib.util

                assert importlib.util.find_spec(words[2]), f"{_id(path, line)}: no module {words[2]}"
            elif words[0] in ("python", "python3") and len(words) > 1 and words[1].endswith(".py"):
                assert (REPO / words[1]).is_file(), f"{_id(path, line)}: no script {words[1]}"
    assert checked or "las2" not in code.replace("las2.", "").replace("las2_", ""), "no las2 command recognised"


def test_packaged_presets_named_in_docs_exist():
    from las2.train.config import list_presets

    presets = set(list_presets())
    for path in DOCS:
        for name in re.findall(r"las2:([a-z0-9][a-z0-9-]*)", path.read_text()):
            if name.endswith("-"):  # a family such as las2:default-s-*
                assert any(p.startswith(name) for p in presets), f"{path.relative_to(REPO)}: las2:{name}*"
            else:
                assert name in presets, f"{path.relative_to(REPO)} names the preset las2:{name}, which does not exist"


def test_ci_runs_the_readme_test_command():
    """.ci/run must run the README's set-up command 2 verbatim, and the README keeps exactly two set-up commands."""
    readme = (REPO / "README.md").read_text()
    setup = readme.split("## Set up", 1)[1].split("\n## ", 1)[0]
    (block,) = [code for _, code in code_blocks_text(setup, "bash")]
    commands = _command_lines(block)
    assert len(commands) == 2
    demo, tests = commands
    assert demo.endswith(".venv/bin/las2 demo") and "pip install torch==2.13.0 -e ." in demo
    assert tests.endswith('-m pytest -q -m "not slow"')  # the fast tier
    ci = [line.strip() for line in (REPO / ".ci" / "run").read_text().splitlines()]
    assert tests in ci
    slow = [i for i, line in enumerate(ci) if line.endswith("-m pytest -q -m slow")]
    assert slow and slow[0] > ci.index(tests), ".ci/run runs the slow tier after the README's command"
    assert "source .venv/bin/activate" in readme  # the bare `las2` commands need the environment on PATH
    assert "download.pytorch.org/whl/cpu" in readme  # the CPU-only route
    assert setup.index("Which torch you get") < setup.index("```bash"), "the torch routes come before the commands"


def code_blocks_text(text: str, language: str) -> list[tuple[int, str]]:
    return [(0, m.group(2)) for m in FENCE.finditer(text) if m.group(1).lower() == language]


def test_readme_figure_is_small_and_present():
    readme = (REPO / "README.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", readme)
    assert images, "the README shows a disparity figure"
    for image in images:
        path = REPO / image
        assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size < 300_000
        assert image in readme.split("## The README figure", 1)[1]  # with the command that regenerates it


def test_docs_do_not_point_at_the_shared_folder():
    """Users (pip or clone) do not have ../shared."""
    for path in [*DOCS, REPO / "ARCHITECTURE.md"]:
        text = path.read_text()
        assert "../shared" not in text and "shared/data" not in text, path.relative_to(REPO)


def test_license_ships_with_the_attribution():
    text = (REPO / "LICENSE").read_text()
    assert text.startswith("MIT License") and "Permission is hereby granted, free of charge" in text
    assert "Lite Any Stereo V2" in text and "TomTomTommi/LiteAnyStereo" in text and "Jing et al." in text
    card = (REPO / "docs" / "model-card-las2-s.md").read_text()
    for fact in ("CC BY-NC-SA 4.0", "CC BY-NC-SA 3.0", "research use", "non-commercial"):
        assert fact in card, fact


def test_architecture_names_every_module_and_preset_family():
    text = (REPO / "ARCHITECTURE.md").read_text()
    missing = [
        str(p.relative_to(REPO))
        for p in sorted((REPO / "las2").rglob("*.py"))
        if p.name != "__init__.py" and not re.search(rf"(?<![\w]){re.escape(p.stem)}(?![\w])", text)
    ]
    assert not missing, f"ARCHITECTURE.md does not mention {missing}"
    assert "las2/configs/" in text and "las2:NAME" in text
