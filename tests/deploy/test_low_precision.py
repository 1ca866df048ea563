"""The supported low-precision CPU path (``precision="bf16"``) and its fp32 fallback.

Stated tolerances (docs/deployment.md §7), on the real Motorcycle pair (scikit-image) at 192×320 with the
shipped LAS2-S weights against the fp32 reference model: mean |Δd| ≤ 0.05 px (measured 0.020), max ≤ 1 px
(measured 0.19), mean |Δconfidence| ≤ 0.02 (measured 0.0013). Other models (reference random weights, no
trained checkpoint ships): mean ≤ 0.1 px.
"""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

import las2
from las2.deploy import precision as precision_module
from las2.deploy.inference import optimize_for_inference
from las2.deploy.precision import PrecisionFallbackWarning, check_precision, cpu_flags, resolve_precision
from las2.errors import InputError

needs_native_bf16 = pytest.mark.skipif(
    not precision_module.cpu_bf16_support()[0], reason="this CPU has no native bf16 (AMX-BF16 / AVX512-BF16)"
)


@pytest.fixture(scope="module")
def shipped_s() -> torch.nn.Module:
    from las2.models.pretrained import default_weights

    path = default_weights("las2-s")
    if path is None:
        pytest.skip("no shipped LAS2-S weights")
    return las2.create_model("las2-s", weights=path).eval()


@pytest.fixture(scope="module")
def real_pair() -> tuple[torch.Tensor, torch.Tensor]:
    pytest.importorskip("skimage")
    from las2.inference.sample import sample_pair

    left, right = sample_pair(192, 320)
    return torch.from_numpy(left), torch.from_numpy(right)


@needs_native_bf16
def test_bf16_weight_cast_within_tolerance_of_fp32_on_a_real_pair(shipped_s, real_pair):
    left, right = real_pair
    fast = optimize_for_inference(shipped_s, precision="bf16")
    assert fast.compute_dtype == torch.bfloat16
    assert all(p.dtype == torch.bfloat16 for p in fast.model.cost_agg.parameters())  # weights cast once
    with torch.inference_mode():
        ref_disp, ref_conf = shipped_s.infer(left, right)
        disp, conf = fast.infer(left, right)
    assert disp.dtype == torch.float32 and conf.dtype == torch.float32
    diff = (disp - ref_disp).abs()
    assert diff.mean().item() <= 0.05
    assert diff.max().item() <= 1.0
    assert (conf - ref_conf).abs().mean().item() <= 0.02
    assert 0.0 <= conf.min().item() and conf.max().item() <= 1.0
    # bf16 really changed the computation (not silently fp32): the outputs differ from fp32 at rounding level
    assert diff.max().item() > 1e-4


@needs_native_bf16
def test_stereo_matcher_precision_bf16_eager_and_optimized(shipped_s, real_pair):
    left, right = (t[0, :, :96, :160].permute(1, 2, 0).numpy().astype(np.uint8) for t in real_pair)
    ref = las2.StereoMatcher(shipped_s).predict(left, right).disparity
    eager = las2.StereoMatcher(shipped_s, precision="bf16")  # autocast on the original model
    assert eager.precision == "bf16" and eager.amp == "bf16"
    fast = las2.StereoMatcher(copy.deepcopy(shipped_s), optimize=True, precision="bf16")
    assert fast.model.compute_dtype == torch.bfloat16 and fast.amp is None
    for matcher in (eager, fast):
        disp = matcher.predict(left, right).disparity
        assert disp.dtype == np.float32 and disp.shape == ref.shape
        assert np.abs(disp - ref).mean() <= 0.05


@pytest.mark.slow
@needs_native_bf16
@pytest.mark.parametrize("name", ["las2-m", "las2-h"])
def test_bf16_other_models_close_to_fp32(name, shared_dir: Path):
    weights = None
    if name == "las2-h":
        weights = shared_dir / "reference" / "las2" / "las2_h_random.safetensors"
        if not weights.is_file():
            pytest.skip(f"reference LAS2-H weights missing at {weights}")
    torch.manual_seed(0)
    model = las2.create_model(name, weights=weights).eval()
    left = torch.rand(1, 3, 64, 192) * 255
    right = torch.roll(left, -6, dims=-1)
    with torch.inference_mode():
        ref, _ = optimize_for_inference(model).infer(left, right)
        disp, conf = optimize_for_inference(model, precision="bf16").infer(left, right)
    assert torch.isfinite(disp).all() and disp.dtype == torch.float32
    assert (disp - ref).abs().mean().item() <= 0.1


def _no_native_bf16() -> tuple[bool, str]:
    return False, "simulated CPU without AMX-BF16 / AVX512-BF16"


def test_fallback_to_fp32_where_bf16_instructions_are_missing(monkeypatch, model_s):
    monkeypatch.setattr(precision_module, "cpu_bf16_support", _no_native_bf16)
    with pytest.warns(PrecisionFallbackWarning, match="falls back to fp32: simulated CPU"):
        assert resolve_precision("bf16", "cpu") == "fp32"
    with pytest.warns(PrecisionFallbackWarning):
        matcher = las2.StereoMatcher(model_s, optimize=False, precision="bf16")
    assert matcher.precision == "fp32" and matcher.amp is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionFallbackWarning)
        assert resolve_precision("fp32", "cpu") == "fp32"  # no warning when nothing is asked
        assert resolve_precision("bf16", "cuda") == "bf16"  # the CPU check does not apply to CUDA


def test_benchmarks_get_a_note_where_bf16_is_emulated(monkeypatch):
    monkeypatch.setattr(precision_module, "cpu_bf16_support", _no_native_bf16)
    note = precision_module.emulated_bf16_note()
    assert note is not None and note.startswith("note: simulated CPU without AMX-BF16") and "\n" not in note
    monkeypatch.setattr(precision_module, "cpu_bf16_support", lambda: (True, "native bf16 instructions: amx_bf16"))
    assert precision_module.emulated_bf16_note() is None


def test_cli_prints_one_warning_line_when_bf16_is_missing(monkeypatch, tmp_path: Path, capsys):
    from PIL import Image

    from las2.cli import main

    monkeypatch.setattr(precision_module, "cpu_bf16_support", _no_native_bf16)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)
    Image.fromarray(image).save(tmp_path / "l.png")
    Image.fromarray(np.roll(image, -3, axis=1)).save(tmp_path / "r.png")
    argv = ["predict", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "-o", str(tmp_path / "out")]
    argv += ["--model", "las2-s", "--weights", "random", "--device", "cpu", "--precision", "bf16", "--optimize"]
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    lines = [ln for ln in err if ln.startswith("las2: warning:")]
    assert lines == ["las2: warning: precision bf16 falls back to fp32: simulated CPU without AMX-BF16 / AVX512-BF16"]
    assert not any("Traceback" in ln or "PrecisionFallbackWarning" in ln for ln in err)
    assert (tmp_path / "out" / "l_disp.pfm").is_file()


def test_precision_names_are_checked(tmp_path: Path):
    assert check_precision(None) == "fp32"
    assert check_precision("BF16") == "bf16"
    with pytest.raises(InputError, match="int8 is not offered"):
        check_precision("int8")
    with pytest.raises(InputError, match="contradict"):
        las2.StereoMatcher("las2-s", weights=None, precision="bf16", amp="fp16")
    with pytest.raises(ValueError, match="optimised copy runs in fp32 or bf16"):
        optimize_for_inference(las2.create_model("las2-s"), precision="fp16")


def test_cpu_flags_are_read_from_cpuinfo(tmp_path: Path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu avx512f amx_bf16 amx_tile\n\nprocessor\t: 1\nflags\t: fpu\n")
    assert {"avx512f", "amx_bf16"} <= cpu_flags(str(info))
    assert "fpu" in cpu_flags(str(info)) and cpu_flags(str(tmp_path / "missing")) == frozenset()


def test_bench_says_why_bf16_autocast_is_slow_where_it_is_emulated(monkeypatch, capsys):
    from las2.cli import main

    argv = ["bench", "--model", "las2-s", "--device", "cpu", "--threads", "1", "--size", "32x64"]
    argv += ["--runs", "1", "--warmup", "0", "--no-isolate", "--amp", "bf16"]
    monkeypatch.setattr(precision_module, "cpu_bf16_support", _no_native_bf16)
    assert main(argv) == 0
    lines = capsys.readouterr().err.splitlines()
    notes = [ln for ln in lines if "bf16" in ln and "deprecated" not in ln]
    reason = _no_native_bf16()[1]
    assert notes == [f"las2 bench: note: {reason}; --amp bf16 runs without native instructions here"]
    assert [ln for ln in lines if "deprecated" in ln] == [
        "las2: warning: --amp bf16 is deprecated (next release drops it); use --precision"
    ]
    monkeypatch.setattr(precision_module, "cpu_bf16_support", lambda: (True, "native bf16 instructions: amx_bf16"))
    assert main(argv) == 0
    assert not [ln for ln in capsys.readouterr().err.splitlines() if "native instructions" in ln]
