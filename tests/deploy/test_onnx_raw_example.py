"""The raw-graph example of docs/deployment.md (numpy + onnxruntime, no las2) gives las2's own disparities."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

pytestmark = pytest.mark.slow  # ONNX export

DOC = Path(__file__).resolve().parents[2] / "docs" / "deployment.md"
BLOCK = re.compile(r"^```python\n(.*?)^```", re.M | re.S)
LAS2_IMPORT = re.compile(r"^\s*(import|from)\s+las2\b", re.M)


def raw_example() -> str:
    """The one python block of the page that calls onnxruntime without las2."""
    (code,) = [c for c in BLOCK.findall(DOC.read_text()) if "InferenceSession" in c and not LAS2_IMPORT.search(c)]
    return code


def test_the_example_imports_no_las2_and_has_about_ten_lines() -> None:
    code = raw_example()
    lines = [ln for ln in code.splitlines() if ln.strip() and not ln.startswith("#")]
    assert len(lines) <= 14
    assert 'mode="edge"' in code and "% 32" in code


def test_the_example_matches_onnx_matcher_and_stereo_matcher(model_s, tmp_path: Path) -> None:
    from skimage.data import stereo_motorcycle

    import las2
    from las2.deploy.onnx import export_onnx
    from las2.inference.onnx import OnnxMatcher

    left, right, _ = stereo_motorcycle()
    left, right = (np.ascontiguousarray(im[180:281, 300:529]) for im in (left, right))  # 101×229: odd padding
    for name, image in (("left.png", left), ("right.png", right)):
        Image.fromarray(image).save(tmp_path / name)
    graph = export_onnx(model_s, tmp_path / "las2_s.onnx", 128, 256)  # the padded size of the pair
    # sys.modules["las2"] = None makes any import of las2 fail: the example runs on numpy, PIL and onnxruntime
    code = "import sys\nsys.modules['las2'] = None\n" + raw_example()
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    raw = np.load(tmp_path / "disparity.npy")
    assert raw.shape == (101, 229) and raw.dtype == np.float32

    onnx = OnnxMatcher(graph, threads=1).predict(left, right).disparity
    np.testing.assert_allclose(raw, onnx, rtol=0, atol=1e-5)
    torch_result = las2.StereoMatcher(model_s).predict(left, right).disparity
    assert np.abs(raw - torch_result).max() <= 1e-3

    # the rule matters: the same graph on bottom-right padding gives other disparities
    def bottom_right(image: np.ndarray) -> np.ndarray:
        padded = np.pad(image, ((0, 27), (0, 27), (0, 0)), mode="edge").astype(np.float32)
        return padded.transpose(2, 0, 1)[None]

    other = OnnxMatcher(graph, threads=1).run(bottom_right(left), bottom_right(right))[0][0, 0, :101, :229]
    assert np.abs(other - raw).mean() > 0.05
