"""Stereo rigs: calibrations, rectification, the vertical-offset check, camera intrinsics, video and unrectified input.

- :mod:`las2.rig.calibration`: :class:`StereoCalibration` and the OpenCV / ROS / KITTI calibration readers;
- :mod:`las2.rig.rectifier`: :class:`StereoRectifier` (maps from a calibration, applied to each pair);
- :mod:`las2.rig.epipolar_check`: how far a rectified pair is from horizontal epipolar lines;
- :mod:`las2.rig.camera`: :class:`StereoIntrinsics` (f, cx, cy in px, baseline in metres) and point clouds;
- :mod:`las2.rig.video`: stereo video in (side by side or two files) and disparity video out;
- :mod:`las2.rig.unrectified`: synthetic rigs that turn a rectified pair into an unrectified one (for tests).

The names below load their module on first use.
"""

from __future__ import annotations

from las2._package import lazy_getattr

_LAZY = {
    "CalibrationError": "las2.rig.calibration",
    "StereoCalibration": "las2.rig.calibration",
    "read_calibration": "las2.rig.calibration",
    "read_opencv_calibration": "las2.rig.calibration",
    "read_ros_calibration": "las2.rig.calibration",
    "read_kitti_calibration": "las2.rig.calibration",
    "rodrigues": "las2.rig.calibration",
    "StereoRectifier": "las2.rig.rectifier",
    "VerticalOffset": "las2.rig.epipolar_check",
    "vertical_offset": "las2.rig.epipolar_check",
    "StereoIntrinsics": "las2.rig.camera",
    "read_intrinsics": "las2.rig.camera",
    "disparity_to_points": "las2.rig.camera",
    "StereoFrames": "las2.rig.video",
    "VideoWriter": "las2.rig.video",
    "predict_video": "las2.rig.video",
    "split_side_by_side": "las2.rig.video",
}

__all__ = sorted(_LAZY)

__getattr__ = lazy_getattr(__name__, _LAZY)
