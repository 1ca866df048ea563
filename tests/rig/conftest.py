"""Fixtures for rectification and video tests: a synthetic unrectified rig built from MiddEval3 Motorcycle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2", reason="rectification needs OpenCV (pip install 'las2[rig]')")


@pytest.fixture(scope="session")
def distorted_motorcycle(motorcycle: Path, tmp_path_factory) -> dict:
    """Motorcycle (rectified) warped into the raw images of a rig with a known rotation (≈0.5–0.9°), a 2 %
    focal-length difference and radial distortion; the rig's OpenCV YAML calibration is written beside them."""
    from PIL import Image

    from las2.rig.unrectified import make_rig, unrectify_pair

    left = np.asarray(Image.open(motorcycle / "im0.png").convert("RGB"))
    right = np.asarray(Image.open(motorcycle / "im1.png").convert("RGB"))
    h, w = left.shape[:2]
    rig = make_rig(w, h, focal=999.421, baseline=0.193)
    raw = unrectify_pair(left, right, rig, alpha=0.0)
    root = tmp_path_factory.mktemp("distorted_motorcycle")
    Image.fromarray(raw["left"]).save(root / "left.png")
    Image.fromarray(raw["right"]).save(root / "right.png")
    (root / "stereo.yaml").write_text(rig.to_opencv_yaml())
    return {"root": root, "rig": rig, "raw": raw, "left": left, "right": right}
