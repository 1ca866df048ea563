"""``torch.compile`` for inference: ``StereoMatcher(compile=True)``, ``las2 predict/eval --compile`` and the
uncompiled fallback where compiling fails (``las2.deploy.runtime.CompiledModel``)."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor, nn

import las2
from las2.deploy.runtime import CompiledModel, CompileFallbackWarning
from las2.errors import InputError


class TinyStereo(nn.Module):
    """A two-layer stand-in with the LAS2 contract: (left, right) B×3×H×W → disparity, confidence B×1×H×W."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.conv = nn.Conv2d(6, 2, 3, padding=1)

    def forward(self, left: Tensor, right: Tensor, test_mode: bool = True) -> Tensor:
        return self.infer(left, right)[0]

    def infer(self, left: Tensor, right: Tensor) -> tuple[Tensor, Tensor]:
        if left.shape != right.shape:
            raise ValueError("left and right differ in size")
        out = self.conv(torch.cat([left, right], dim=1) / 255.0)
        return torch.relu(out[:, :1]) * 10.0, torch.sigmoid(out[:, 1:])


@pytest.fixture
def no_cxx_compiler():
    """Inductor pointed at a C++ compiler that does not exist (a machine without one)."""
    import torch._inductor.config as inductor_config

    torch._dynamo.reset()
    with inductor_config.patch({"cpp.cxx": (None, "/nonexistent/g++")}):
        yield
    torch._dynamo.reset()


def _pair(height: int = 32, width: int = 64) -> tuple[Tensor, Tensor]:
    generator = torch.Generator().manual_seed(1)
    left = torch.rand(1, 3, height, width, generator=generator) * 255
    return left, torch.roll(left, -2, dims=3)


def test_compile_failure_warns_once_and_runs_uncompiled(no_cxx_compiler) -> None:
    model = TinyStereo().eval()
    left, right = _pair()
    compiled = CompiledModel(model)
    with torch.inference_mode():
        expected = model.infer(left, right)
        with pytest.warns(CompileFallbackWarning, match="running TinyStereo uncompiled: .*C\\+\\+ compiler"):
            first = compiled.infer(left, right)
        with warnings.catch_warnings():
            warnings.simplefilter("error", CompileFallbackWarning)
            second = compiled.infer(left, right)  # no second warning, no second attempt
    assert not compiled.compiled
    for got in (first, second):
        torch.testing.assert_close(got[0], expected[0], rtol=0, atol=0)
        torch.testing.assert_close(got[1], expected[1], rtol=0, atol=0)


def test_compile_failure_raises_without_fallback(no_cxx_compiler) -> None:
    from torch._dynamo.exc import BackendCompilerFailed

    compiled = CompiledModel(TinyStereo().eval(), fallback=False)
    with pytest.raises(BackendCompilerFailed), torch.inference_mode():
        compiled.infer(*_pair())


def test_errors_of_the_model_itself_are_not_swallowed() -> None:
    compiled = CompiledModel(TinyStereo().eval())
    left, _ = _pair(32, 64)
    _, right = _pair(32, 96)
    with pytest.raises(ValueError, match="differ in size"), torch.inference_mode():
        compiled.infer(left, right)
    assert compiled.compiled


@pytest.mark.parametrize("name", ["las2-s", "las2-h"])
def test_matcher_compiles_the_compiler_suited_fast_copy(monkeypatch, name: str) -> None:
    """With optimize, the copy handed to torch.compile is built with COMPILE_OPTIONS (plain FasterNet blocks; for
    LAS2-H without its CPU components) and the compiled runner is what predict calls; its output is that of the
    uncompiled fast path."""
    from las2.deploy.blocks import GemmFasterNetBlock
    from las2.deploy.inference import COMPILE_OPTIONS
    from las2.models.layers import FasterNetBlock

    compiled: list[object] = []

    def recording_compile(fn, *args, **kwargs):  # record what is compiled, and that predict goes through it
        compiled.append(fn)

        def run(*a, **k):
            run.calls += 1
            return fn(*a, **k)

        run.calls = 0
        return run

    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (60, 120, 3), dtype=np.uint8)
    right = np.roll(left, -3, axis=1)
    torch.manual_seed(3)
    plain = las2.StereoMatcher(name, weights=None, optimize=True)
    expected = plain.predict(left, right)
    monkeypatch.setattr(torch, "compile", recording_compile)
    torch.manual_seed(3)
    matcher = las2.StereoMatcher(name, weights=None, optimize=True, compile=True)
    got = matcher.predict(left, right)
    modules = list(matcher.model.modules())
    assert matcher.model.options == COMPILE_OPTIONS
    assert not any(isinstance(m, GemmFasterNetBlock) for m in modules)
    assert any(isinstance(m, FasterNetBlock) for m in modules)
    assert any(getattr(fn, "__self__", None) is matcher.model for fn in compiled)  # its infer was compiled
    assert matcher._compiled._infer.calls == 1
    np.testing.assert_allclose(got.disparity, expected.disparity, atol=1e-3)
    np.testing.assert_allclose(got.confidence, expected.confidence, atol=1e-4)


def test_compile_is_refused_where_it_does_not_apply(tmp_path: Path) -> None:
    from las2.inference.matchers import build_matcher

    with pytest.raises(InputError, match="compile"):
        build_matcher(str(tmp_path / "x.onnx"), compile=True)
    with pytest.raises(InputError, match="compile"):
        build_matcher("sgbm", weights=None, compile=True)


@pytest.mark.slow
def test_cli_compile_fallback_is_one_warning_line(no_cxx_compiler, tmp_path: Path, capsys) -> None:
    from PIL import Image

    from las2.cli import main

    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)
    Image.fromarray(image).save(tmp_path / "l.png")
    Image.fromarray(np.roll(image, -3, axis=1)).save(tmp_path / "r.png")
    argv = ["predict", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "-o", str(tmp_path / "out")]
    argv += ["--model", "las2-s", "--weights", "random", "--device", "cpu", "--compile"]
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    lines = [ln for ln in err if ln.startswith("las2: warning:")]
    assert len(lines) == 1 and lines[0].startswith("las2: warning: torch.compile failed, running InferenceModel")
    assert not any("Traceback" in ln for ln in err)
    assert (tmp_path / "out" / "l_disp.pfm").is_file()


def _working_cxx() -> bool:
    import torch._inductor.config as inductor_config

    return shutil.which(inductor_config.cpp.cxx[1] or "g++") is not None


@pytest.mark.slow
@pytest.mark.skipif(not _working_cxx(), reason="no C++ compiler for torch.compile's CPU backend")
def test_compiled_tiny_model_matches_eager() -> None:
    torch._dynamo.reset()
    model = TinyStereo().eval()
    left, right = _pair()
    compiled = CompiledModel(model, dynamic=False)
    with torch.inference_mode(), warnings.catch_warnings():
        warnings.simplefilter("error", CompileFallbackWarning)
        got = compiled.infer(left, right)
        expected = model.infer(left, right)
    assert compiled.compiled
    torch.testing.assert_close(got[0], expected[0], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(got[1], expected[1], rtol=1e-4, atol=1e-4)
