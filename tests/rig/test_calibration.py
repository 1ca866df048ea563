"""Calibration readers (OpenCV YAML/JSON, ROS camera_info, KITTI raw), validation and the rectifier's geometry."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from las2.rig import (
    CalibrationError,
    StereoCalibration,
    StereoRectifier,
    read_calibration,
    rodrigues,
)

cv2 = pytest.importorskip("cv2")


def _rig(width: int = 320, height: int = 240) -> StereoCalibration:
    from las2.rig.unrectified import make_rig

    return make_rig(width, height, focal=300.0, baseline=0.12)


def _assert_same(a: StereoCalibration, b: StereoCalibration, atol: float = 1e-9) -> None:
    for name in ("K1", "D1", "K2", "D2", "R", "T"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, err_msg=name)
    assert a.image_size == b.image_size


def test_opencv_yaml_round_trip_and_cv2_reads_it(tmp_path: Path) -> None:
    rig = _rig()
    path = tmp_path / "stereo.yaml"
    path.write_text(rig.to_opencv_yaml())
    _assert_same(read_calibration(path), rig)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)  # it is a valid FileStorage file
    np.testing.assert_allclose(fs.getNode("R").mat(), rig.R)
    fs.release()


def test_opencv_yaml_written_by_filestorage(tmp_path: Path) -> None:
    rig = _rig()
    path = tmp_path / "calib.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in (("M1", rig.K1), ("dist1", rig.D1[None]), ("M2", rig.K2), ("dist2", rig.D2[None])):
        fs.write(key, value)
    fs.write("R", cv2.Rodrigues(rig.R)[0])  # a rotation vector is accepted too
    fs.write("T", rig.T.reshape(3, 1) * 1000.0)  # millimetres
    fs.write("image_width", rig.image_size[0])
    fs.write("image_height", rig.image_size[1])
    fs.release()
    assert path.read_text().startswith("%YAML")  # OpenCV 4 writes %YAML:1.0, OpenCV 5 %YAML 1.2
    _assert_same(read_calibration(path, units="mm"), rig, atol=1e-7)


def test_opencv_json_layout(tmp_path: Path) -> None:
    rig = _rig()

    def mat(a: np.ndarray) -> dict:
        a = np.atleast_2d(a)
        return {
            "type_id": "opencv-matrix",
            "rows": a.shape[0],
            "cols": a.shape[1],
            "dt": "d",
            "data": a.ravel().tolist(),
        }

    doc = {
        "cameraMatrix1": mat(rig.K1),
        "distCoeffs1": mat(rig.D1),
        "cameraMatrix2": mat(rig.K2),
        "distCoeffs2": mat(rig.D2),
        "R": mat(rig.R),
        "T": mat(rig.T.reshape(3, 1)),
        "imageSize": list(rig.image_size),
    }
    path = tmp_path / "stereo.json"
    path.write_text(json.dumps(doc))
    _assert_same(read_calibration(path), rig)


def _ros_info(k, d, r, p, size) -> dict:
    def m(a: np.ndarray) -> dict:
        a = np.atleast_2d(a)
        return {"rows": a.shape[0], "cols": a.shape[1], "data": a.ravel().tolist()}

    return {
        "image_width": size[0],
        "image_height": size[1],
        "camera_name": "cam",
        "camera_matrix": m(k),
        "distortion_model": "plumb_bob",
        "distortion_coefficients": m(d),
        "rectification_matrix": m(r),
        "projection_matrix": m(p),
    }


def test_ros_camera_info_pair(tmp_path: Path) -> None:
    import yaml

    rig = _rig()
    r1, r2, p1, p2, *_ = cv2.stereoRectify(
        rig.K1, rig.D1, rig.K2, rig.D2, rig.image_size, rig.R, rig.T.reshape(3, 1), alpha=0
    )
    left = _ros_info(rig.K1, rig.D1, r1, p1, rig.image_size)
    right = _ros_info(rig.K2, rig.D2, r2, p2, rig.image_size)
    (tmp_path / "left.yaml").write_text(yaml.safe_dump(left))
    (tmp_path / "right.yaml").write_text(yaml.safe_dump(right))
    _assert_same(read_calibration(tmp_path / "left.yaml", tmp_path / "right.yaml"), rig, atol=1e-8)
    # one file with both cameras, as the message fields K D R P
    msg = {
        side: {
            "width": rig.image_size[0],
            "height": rig.image_size[1],
            "distortion_model": "plumb_bob",
            "D": info["distortion_coefficients"]["data"],
            "K": info["camera_matrix"]["data"],
            "R": info["rectification_matrix"]["data"],
            "P": info["projection_matrix"]["data"],
        }
        for side, info in (("left", left), ("right", right))
    }
    (tmp_path / "both.yaml").write_text(yaml.safe_dump(msg))
    _assert_same(read_calibration(tmp_path / "both.yaml"), rig, atol=1e-8)
    with pytest.raises(CalibrationError, match="one camera"):
        read_calibration(tmp_path / "left.yaml")


def test_kitti_raw_cam_to_cam(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    poses = {c: (rodrigues(rng.normal(0, 0.01, 3)), rng.normal(0, 0.01, 3)) for c in range(4)}
    poses[0] = (np.eye(3), np.zeros(3))
    for c, x in ((1, -0.54), (2, 0.06), (3, -0.48)):
        poses[c] = (poses[c][0], poses[c][1] + [x, 0, 0])
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for c, (r, t) in poses.items():
        k = np.array([[960.0 + c, 0, 690.0], [0, 958.0, 240.0 + c], [0, 0, 1]])
        d = np.array([-0.37, 0.2, 0.001, 0.001, -0.07]) * (1 + 0.1 * c)
        for key, v in (("S", [1392, 512]), ("K", k), ("D", d), ("R", r), ("T", t)):
            lines.append(f"{key}_{c:02d}: " + " ".join(f"{x:.12e}" for x in np.ravel(v)))
        lines.append(f"S_rect_{c:02d}: 1.242000e+03 3.750000e+02")
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text("\n".join(lines) + "\n")
    calib = read_calibration(path)  # cameras 02 / 03
    assert calib.image_size == (1392, 512)
    np.testing.assert_allclose(calib.K1[1, 2], 242.0)
    x0 = rng.normal(0, 5, (10, 3)) + [0, 0, 20]  # points in camera 00
    x2 = x0 @ poses[2][0].T + poses[2][1]
    x3 = x0 @ poses[3][0].T + poses[3][1]
    np.testing.assert_allclose(x2 @ calib.R.T + calib.T, x3, atol=1e-9)
    grey = read_calibration(path, kitti_cameras=(0, 1))
    assert grey.baseline == pytest.approx(np.linalg.norm(poses[1][1]), rel=1e-9)
    path.write_text("\n".join(line for line in lines if not line.startswith("D_03")) + "\n")
    with pytest.raises(CalibrationError, match="missing D_03"):
        read_calibration(path)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"R": np.zeros((3, 3))}, "R is singular"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "not a rotation"),
        ({"R": np.eye(3) * 1.1}, "not a rotation"),
        ({"T": np.zeros(3)}, "no baseline"),
        ({"K1": np.eye(3) * -1}, "not a camera matrix"),
        ({"D2": np.zeros(3)}, "distortion coefficients"),
    ],
)
def test_bad_calibration_values(change: dict, message: str) -> None:
    rig = _rig()
    fields = {n: getattr(rig, n) for n in ("K1", "D1", "K2", "D2", "R", "T", "image_size")}
    fields.update(change)
    with pytest.raises(CalibrationError, match=message):
        StereoCalibration(**fields)


def test_swapped_and_vertical_rigs_are_refused() -> None:
    rig = _rig()
    swapped = StereoCalibration(rig.K1, rig.D1, rig.K2, rig.D2, rig.R, -rig.T, rig.image_size)
    with pytest.raises(CalibrationError, match="swapped"):
        StereoRectifier(swapped)
    vertical = StereoCalibration(rig.K1, rig.D1, rig.K2, rig.D2, np.eye(3), [0.0, -0.1, 0.0], rig.image_size)
    with pytest.raises(CalibrationError, match="vertical stereo rig"):
        StereoRectifier(vertical)


def test_q_intrinsics_equal_opencv_reprojection() -> None:
    from las2.rig.camera import disparity_to_points

    rect = StereoRectifier(_rig(), alpha=0.5)
    assert rect.baseline == pytest.approx(0.12 * np.sqrt(1 + (0.002**2 + 0.001**2) / 0.12**2), rel=1e-9)
    d = np.random.default_rng(0).uniform(2, 40, (240, 320)).astype(np.float32)
    points, index = disparity_to_points(d, rect.intrinsics)
    reference = cv2.reprojectImageTo3D(d, rect.Q).reshape(-1, 3)[index]
    np.testing.assert_allclose(points, reference, rtol=1e-5, atol=1e-6)


def test_maps_are_cached_across_instances_and_sizes_checked() -> None:
    rig = _rig()
    a, b = StereoRectifier(rig), StereoRectifier(_rig())
    assert a._maps()[0] is b._maps()[0]
    assert StereoRectifier(rig, alpha=1.0)._maps()[0] is not a._maps()[0]
    with pytest.raises(CalibrationError, match=r"160×120 but .* 320×240"):
        a.rectify(np.zeros((120, 160, 3), np.uint8), np.zeros((120, 160, 3), np.uint8))


def test_unrectify_disparity_samples_the_rectified_map_where_each_raw_pixel_lands() -> None:
    rig = _rig()
    rect = StereoRectifier(rig, alpha=0.0)
    w, h = rig.image_size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    ramp = 5.0 + 0.05 * u + 0.01 * v  # a smooth rectified-frame map
    back = rect.unrectify_disparity(ramp, interpolation="linear")
    raw = np.array([[10.0, 12.0], [160.0, 120.0], [300.0, 200.0], [2.0, 2.0]])
    q = cv2.undistortPoints(raw.reshape(-1, 1, 2), rig.K1, rig.D1, R=rect.R1, P=rect.P1).reshape(-1, 2)
    for (x, y), (qx, qy) in zip(raw.astype(int), q, strict=True):
        inside = 0 <= qx <= w - 1 and 0 <= qy <= h - 1
        if inside:
            assert back[y, x] == pytest.approx(5.0 + 0.05 * qx + 0.01 * qy, abs=0.02)
        else:
            assert np.isnan(back[y, x])
    assert np.isnan(back).any() and np.isfinite(back).mean() > 0.7  # alpha=0 crops: the raw corners are holes
