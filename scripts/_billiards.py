"""The real iPhone video in ``../shared/data/realshake_iphone_billiards``, read as its owner would.

``imu.csv`` is ``timestamp, a_x, a_y, a_z, alpha_x, alpha_y, alpha_z`` (seconds on the frames'
clock, m/s², gyro in rad/s): read with ``columns``, on its own clock. ``camera_matrix.csv`` is K
at 1920 x 1440 in pixels: written as a profile with ``focal_length_px`` and ``principal_point``.
``opencv_poses.csv`` holds one timestamp per frame and ARKit's orientations in the OpenCV camera
frame (relative to the first); ``odometry.csv`` the exposure time (10 ms). Frame ``rgb/k`` is
``opencv_poses.csv`` row ``k``, which is ``odometry.csv`` row ``k + 1`` (the publishing code aligns
"the second timestamp" with the first frame; across the 50 ms drop between odometry rows 22 and 23
the frames agree with ``k + 1``, not ``k``: the research note of issue 29). Which instant of the
exposure a stamp marks is not given (:data:`STAMP`: taken as the middle until a calibration says
otherwise).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "realshake_iphone_billiards"
COLUMNS = {"time": "timestamp", "gyro": ["alpha_x", "alpha_y", "alpha_z"], "accel": ["a_x", "a_y", "a_z"]}
COLUMNS_FLAG = "time=timestamp,gyro=alpha_x:alpha_y:alpha_z,accel=a_x:a_y:a_z"
CAM_R_IMU = [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]
"""The publishing code's map from OpenCV camera axes to the gyro's (a proper rotation, its own inverse)."""
FRAMES = 60
STAMP = "middle"


def read_log(data: Path = DATA):
    import torchdeblur as td

    return td.read_imu(data / "imu.csv", columns=COLUMNS)


def frame_paths(data: Path = DATA) -> list:
    return [data / "rgb" / f"{k:06d}.jpg" for k in range(FRAMES)]


def frame_stamps(data: Path = DATA) -> tuple:
    """``(stamps (60,), exposure)``: the frames' timestamps on the log's clock (``opencv_poses.csv``
    rows 0-59, the frames' own) and their exposure time, seconds."""
    stamps = np.genfromtxt(data / "opencv_poses.csv", delimiter=",", skip_header=1)[:FRAMES, 0]
    exposure = float(np.unique(np.genfromtxt(data / "odometry.csv", delimiter=",", skip_header=1)[:, 9])[0])
    return stamps, exposure


def exposure_starts(stamps: np.ndarray, exposure: float, stamp: str = STAMP) -> np.ndarray:
    """The first row's exposure start for each stamp, if it marks the exposure's ``"start"`` or ``"middle"``."""
    return stamps - (0.5 * exposure if stamp == "middle" else 0.0)


def write_profile(path: Path, data: Path = DATA, **values) -> Path:
    """The profile of the published K, in pixels (no EXIF, no physical focal length needed)."""
    import torchdeblur as td

    k = np.loadtxt(data / "camera_matrix.csv", delimiter=",")
    cam = td.Camera(focal_length_px=float(k[0, 0]), principal_point=(float(k[0, 2]), float(k[1, 2])),
                    image_size=(1440, 1920), cam_R_imu=CAM_R_IMU, **values)
    if abs(k[0, 0] - k[1, 1]) > 1e-6 * k[0, 0]:
        raise ValueError(f"fx = {k[0, 0]} and fy = {k[1, 1]} differ: a Camera has one focal length")
    return cam.to_profile(path, comment=f"from {data / 'camera_matrix.csv'} (OpenCV K at 1920 x 1440, pixels)")


def poses(data: Path = DATA) -> tuple:
    """``(times (M,), world_R_cam (M, 3, 3))`` from ``opencv_poses.csv`` (OpenCV camera frame,
    quaternions x, y, z, w; used with :data:`CAM_R_IMU` as they are)."""
    from scipy.spatial.transform import Rotation

    rows = np.genfromtxt(data / "opencv_poses.csv", delimiter=",", skip_header=1)
    return rows[:, 0], Rotation.from_quat(rows[:, 4:8]).as_matrix()


def calibrated(work: Path, first: int = 4) -> tuple:
    """The video set up as its owner would and calibrated on frames ``first``-59 (frames 0-3 lie before
    the log), stamps taken as mid-exposure, the offset searched +-60 ms:
    ``(log, stamps, exposure, nominal camera, frame paths, Calibration, seconds of the fit)``."""
    import time
    import warnings

    import torchdeblur as td

    log = read_log()
    stamps, exposure = frame_stamps()
    work.mkdir(parents=True, exist_ok=True)
    nominal = td.Camera.from_profile(write_profile(work / "billiards.yaml"))
    paths = [str(p) for p in frame_paths()]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", td.errors.TorchDeblurWarning)  # the frames before the log are left out
        t0 = time.perf_counter()
        cal = td.calibrate(log, nominal, frames=paths[first:], frame_times=stamps[first:], exposure_time=exposure,
                           search=0.06, frame_times_at="middle")
    return log, stamps, exposure, nominal, paths, cal, time.perf_counter() - t0

