"""Orientation oracles: gyro integration (:class:`torchdeblur.motion.Motion`) against real references.

* **iPhone** (``iphone_sensorlogger/2022-09-12_11-36-02``): Core Motion's own ``Orientation.csv``
  quaternions over 6.4 s of vigorous motion (|w| up to 10.6 rad/s, 125 deg total). The relative rotation
  ``R0^T R(t)`` of the oracle must match ours at every sample.
* **Android** (``handheld_android/D1``): 30 Hz visual structure-from-motion poses over 60 s of
  hand-held filming, an independent reference. The gyro-to-pose time shift and the IMU-to-camera
  rotation ``X`` are estimated here (the dataset documents neither), then the gyro-integrated
  relative rotation over 1/30 s ... 1 s windows is compared with the visual one.

Measured (``python scripts/orientation_oracles.py``; bounds below keep some margin):

* iPhone, ``"so3"``: max 0.19 deg, median 0.05 deg; raw-sample Euler step: max 3.0 deg;
  ``"seed"`` (per-axis angles): max 56 deg; the world-frame ``R(t) R0^T`` differs from ours by up
  to 21 deg.
* Android D1: the poses' quaternions are world-to-camera (``R_i R_j^T`` = ``q_i q_j^-1`` is the
  camera's relative rotation from pose ``i`` to ``j``); ``gyro_time = pose_time + 0.067 s``;
  ``X`` within 1.3 deg of the signed permutation ``[[0,-1,0],[-1,0,0],[0,0,-1]]``.
  Error median / 95th percentile (deg): 1/30 s 0.11 / 0.37, 2/30 s 0.15 / 0.48, 4/30 s 0.19 / 0.58,
  7/30 s 0.27 / 0.73, 1 s 0.68 / 1.23 (the growth with length is partly a gyro bias: 0.009 rad/s,
  fitted on the same windows, brings 1 s to 0.46 / 1.06; D1 has no still stretch to estimate it
  from). A Motion per 7/30 s window, its span the window alone: 0.28 / 0.70. Without the time
  shift: 1/30 s 0.25 / 0.69, 7/30 s 0.73 / 1.76; with identity ``cam_R_imu``: 1/30 s 1.0 / 2.5, 7/30 s 7.2 / 16 deg.

The loaders parse the files here (columns matched by name) rather than with ``read_imu``, which
re-bases time; Android poses need the gyro's own clock.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Dict, Optional, Tuple

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from torchdeblur.camera import Camera
from torchdeblur.imu import ImuLog
from torchdeblur.motion import Motion
from torchdeblur.rotation import matrix_to_rotvec, rotation_angle, rotvec_to_matrix

IPHONE = Path("iphone_sensorlogger") / "2022-09-12_11-36-02"
ANDROID = Path("handheld_android") / "D1"
# The signed permutation the Android D1 IMU-to-camera rotation comes out close to (determinant +1).
ANDROID_PERMUTATION = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# Window lengths in pose frames (30 Hz): 1/30 s ... 7/30 s (about 1/4 s), and 1 s.
WINDOW_FRAMES = (1, 2, 4, 7, 30)
# Asserted bounds (deg): (median, 95th percentile), about 1.5x what was measured.
WINDOW_BOUNDS = {1: (0.17, 0.55), 2: (0.23, 0.7), 4: (0.3, 0.85), 7: (0.4, 1.1), 30: (1.0, 1.8)}


# ----- helpers (also used by scripts/orientation_oracles.py) -----


def make_log(time: np.ndarray, gyro: np.ndarray) -> ImuLog:
    """An IMU log of gyro samples ``(N,)``, ``(N, 3)``."""
    return ImuLog(time=time, gyro=gyro)


def make_camera(cam_R_imu: Optional[np.ndarray] = None) -> Camera:
    """Any camera: only ``cam_R_imu`` and the (default, interpolating) gyro smoothing matter here."""
    return Camera(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53), cam_R_imu=cam_R_imu)


def relative_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle of ``a^T b`` per rotation, degrees."""
    return np.degrees(rotation_angle(np.swapaxes(a, -1, -2) @ b))


def load_iphone(root: Path) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, gyro, oracle)``: seconds from the first sample, rad/s (x, y, z), ``R0^T R(t)``."""
    gyro = pd.read_csv(root / "Gyroscope.csv")
    orient = pd.read_csv(root / "Orientation.csv")
    if not np.array_equal(gyro["time"].to_numpy(), orient["time"].to_numpy()):
        raise AssertionError("Gyroscope.csv and Orientation.csv should share timestamps")
    ns = gyro["time"].to_numpy(np.int64)
    t = (ns - ns[0]) * 1e-9
    w = gyro[["x", "y", "z"]].to_numpy(np.float64)  # the file's order is z, y, x
    r = Rotation.from_quat(orient[["qx", "qy", "qz", "qw"]].to_numpy(np.float64)).as_matrix()
    return t, w, np.swapaxes(r[0], -1, -2) @ r


def euler_raw(t: np.ndarray, w: np.ndarray) -> np.ndarray:
    """First-order reference: ``R_{k+1} = R_k exp([w_k] dt_k)`` on the raw samples."""
    steps = rotvec_to_matrix(w[:-1] * np.diff(t)[:, None])
    out = [np.eye(3)]
    for s in steps:
        out.append(out[-1] @ s)
    return np.array(out)


def load_android(root: Path) -> Dict[str, np.ndarray]:
    """Gyro ``t_ns wx wy wz`` and poses ``t_ns px py pz qw qx qy qz`` (seconds on the gyro clock)."""
    g = np.loadtxt(root / "gyroscope.txt")
    p = np.loadtxt(root / "poses.txt")
    quat = p[:, [5, 6, 7, 4]]  # (x, y, z, w) for scipy
    return {
        "t_gyro": g[:, 0] * 1e-9,
        "gyro": g[:, 1:4],
        "t_pose": p[:, 0] * 1e-9,
        "pose_R": Rotation.from_quat(quat).as_matrix(),
    }


def speed_shift(data: Dict[str, np.ndarray], shifts: np.ndarray) -> Tuple[float, float]:
    """``(shift, correlation)`` maximising the correlation of gyro and visual angular speed.

    Rotation invariant (no ``X`` needed). ``gyro_time = pose_time + shift``.
    """
    tp, r = data["t_pose"], data["pose_R"]
    speed_vis = rotation_angle(np.swapaxes(r[:-1], 1, 2) @ r[1:]) / np.diff(tp)
    mid = 0.5 * (tp[1:] + tp[:-1])
    speed_gyro = np.linalg.norm(data["gyro"], axis=1)
    corr = [np.corrcoef(np.interp(mid + s, data["t_gyro"], speed_gyro), speed_vis)[0, 1] for s in shifts]
    k = int(np.argmax(corr))
    return float(shifts[k]), float(corr[k])


# Candidate readings of the pose quaternions: the camera's relative rotation from pose i to j.
POSE_CONVENTIONS: Dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "q_i^-1 q_j (R_i^T R_j: camera-to-world)": lambda ri, rj: np.swapaxes(ri, 1, 2) @ rj,
    "q_j q_i^-1 (R_j R_i^T)": lambda ri, rj: rj @ np.swapaxes(ri, 1, 2),
    "q_i q_j^-1 (R_i R_j^T: world-to-camera)": lambda ri, rj: ri @ np.swapaxes(rj, 1, 2),
    "q_j^-1 q_i (R_j^T R_i)": lambda ri, rj: np.swapaxes(rj, 1, 2) @ ri,
}
WORLD_TO_CAMERA = "q_i q_j^-1 (R_i R_j^T: world-to-camera)"


def gyro_rotations(data: Dict[str, np.ndarray], shift: float, cam_R_imu: Optional[np.ndarray] = None):
    """``(keep, R)``: poses whose shifted time the gyro covers, and ``R(t_pose + shift)``.

    One :class:`Motion` over the whole log; ``R_i^T R_j`` is then the integral over ``[t_i, t_j]``.
    """
    tg = data["t_gyro"]
    tq = data["t_pose"] + shift
    keep = (tq >= tg[0]) & (tq <= tg[-1])
    motion = Motion(make_log(tg, data["gyro"]), make_camera(cam_R_imu), (tg[0], tg[-1]))
    return keep, motion.trajectory(tq[keep], integrator="so3").rotations


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Proper rotation ``X`` minimising ``sum |b_k - X a_k|^2`` (Wahba's problem)."""
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def window_pairs(n: int, frames: int) -> Tuple[np.ndarray, np.ndarray]:
    i = np.arange(n - frames)
    return i, i + frames


def fit_axis_rotation(data, shift: float, convention: str = WORLD_TO_CAMERA, frames=range(6, 16)):
    """``(X, rms residual deg)``: rotation vectors ``phi_cam ~ X phi_imu`` over 0.2-0.5 s windows."""
    keep, r_imu = gyro_rotations(data, shift)
    r_vis = data["pose_R"][keep]
    rel = POSE_CONVENTIONS[convention]
    a, b = [], []
    for k in frames:
        i, j = window_pairs(len(r_vis), k)
        a.append(matrix_to_rotvec(np.swapaxes(r_imu[i], 1, 2) @ r_imu[j]))
        b.append(matrix_to_rotvec(rel(r_vis[i], r_vis[j])))
    a, b = np.concatenate(a), np.concatenate(b)
    x = kabsch(a, b)
    return x, float(np.degrees(np.sqrt(np.mean(np.sum((b - a @ x.T) ** 2, axis=1)))))


def refine_shift(data, bounds=(0.03, 0.1)) -> Tuple[float, np.ndarray]:
    """``(shift, X)`` minimising the axis-fit residual (``X`` refitted at each shift)."""
    res = minimize_scalar(lambda s: fit_axis_rotation(data, s)[1], bounds=bounds, method="bounded",
                          options={"xatol": 2e-4})
    return float(res.x), fit_axis_rotation(data, float(res.x))[0]


def window_errors(data, shift: float, cam_R_imu, frames: int) -> np.ndarray:
    """Angle (deg) between the gyro and visual relative rotations over every ``frames``-frame window."""
    keep, r_cam = gyro_rotations(data, shift, cam_R_imu)
    r_vis = data["pose_R"][keep]
    i, j = window_pairs(len(r_vis), frames)
    vis = POSE_CONVENTIONS[WORLD_TO_CAMERA](r_vis[i], r_vis[j])
    return relative_error_deg(vis, np.swapaxes(r_cam[i], 1, 2) @ r_cam[j])


def short_span_errors(data, shift: float, cam_R_imu, frames: int, every: int = 5) -> np.ndarray:
    """As :func:`window_errors` but with one :class:`Motion` per window, its span the window alone."""
    tg, tp, r = data["t_gyro"], data["t_pose"] + shift, data["pose_R"]
    log, cam = make_log(tg, data["gyro"]), make_camera(cam_R_imu)
    out = []
    for i in range(0, len(tp) - frames, every):
        j = i + frames
        if tp[i] < tg[0] or tp[j] > tg[-1]:
            continue
        traj = Motion(log, cam, (tp[i], tp[j])).trajectory([tp[i], tp[j]])
        vis = POSE_CONVENTIONS[WORLD_TO_CAMERA](r[i : i + 1], r[j : j + 1])
        out.append(relative_error_deg(vis, traj.rotations[-1:])[0])
    return np.array(out)


# ----- iPhone: Core Motion orientation -----


@pytest.fixture(scope="module")
def iphone(shared_data):
    return load_iphone(shared_data / IPHONE)


def test_iphone_so3_matches_core_motion_orientation_at_every_sample(iphone):
    t, w, oracle = iphone
    assert t[-1] > 6.3 and np.degrees(rotation_angle(oracle)).max() > 100  # the whole, vigorous log
    traj = Motion(make_log(t, w), make_camera(), (t[0], t[-1])).trajectory(t, integrator="so3")
    err = relative_error_deg(oracle, traj.rotations)
    assert err.max() < 0.5, f"max {err.max():.3f} deg (measured 0.19)"
    assert np.median(err) < 0.1, f"median {np.median(err):.3f} deg (measured 0.05)"


def test_iphone_first_order_raw_euler_is_measurably_worse(iphone):
    t, w, oracle = iphone
    err = relative_error_deg(oracle, euler_raw(t, w))
    assert err.max() > 2.0, f"raw Euler max {err.max():.3f} deg (measured 3.0)"


def test_iphone_seed_per_axis_integrator_is_far_off(iphone):
    t, w, oracle = iphone
    traj = Motion(make_log(t, w), make_camera(), (t[0], t[-1])).trajectory(t, integrator="seed")
    err = relative_error_deg(oracle, traj.rotations)
    assert err.max() > 20.0, f"seed max {err.max():.3f} deg (measured 56)"


def test_iphone_left_multiplication_does_not_match(iphone, shared_data):
    """The oracle pins the side: ``R0^T R(t)`` (body rates, ``R' = R [w]x``), not ``R(t) R0^T``."""
    t, w, _ = iphone
    orient = pd.read_csv(shared_data / IPHONE / "Orientation.csv")
    r = Rotation.from_quat(orient[["qx", "qy", "qz", "qw"]].to_numpy(np.float64)).as_matrix()
    world_frame = r @ np.swapaxes(r[0], -1, -2)
    traj = Motion(make_log(t, w), make_camera(), (t[0], t[-1])).trajectory(t)
    err = relative_error_deg(world_frame, traj.rotations)
    assert err.max() > 10.0, f"left-multiplied max {err.max():.3f} deg (measured 20.6)"


# ----- Android: visual SfM poses -----


@pytest.fixture(scope="module")
def android(shared_data):
    return load_android(shared_data / ANDROID)


@pytest.fixture(scope="module")
def android_calibration(android):
    """``(shift, X)`` estimated from the data: speed correlation, then the axis fit refined."""
    coarse, _ = speed_shift(android, np.arange(-0.3, 0.3, 0.002))
    shift, x = refine_shift(android, bounds=(coarse - 0.03, coarse + 0.03))
    return shift, x


def test_android_time_shift_from_angular_speed(android):
    shift, corr = speed_shift(android, np.arange(-0.3, 0.3, 0.002))
    assert 0.05 <= shift <= 0.075, shift  # README: pose_time ~ gyro_time - 0.060 s
    assert corr > 0.95, corr  # measured 0.968


def test_android_axis_rotation_is_a_signed_permutation_and_conventions_differ(android, android_calibration):
    shift, x = android_calibration
    assert 0.06 <= shift <= 0.075, shift  # measured 0.067 s
    assert abs(np.linalg.det(x) - 1.0) < 1e-9
    assert np.degrees(rotation_angle(ANDROID_PERMUTATION.T @ x)) < 3.0  # measured 1.3 deg
    residual = {name: fit_axis_rotation(android, shift, name)[1] for name in POSE_CONVENTIONS}
    best = residual.pop(WORLD_TO_CAMERA)
    assert best < 1.0, best  # rms of rotation-vector residuals over 0.2-0.5 s windows, measured ~0.6 deg
    assert min(residual.values()) > 2.0 * best, residual


def test_android_gyro_matches_visual_relative_rotation(android, android_calibration):
    shift, x = android_calibration
    for frames, (med_bound, p95_bound) in WINDOW_BOUNDS.items():
        err = window_errors(android, shift, x, frames)
        assert len(err) > 1700
        med, p95 = np.median(err), np.percentile(err, 95)
        assert med < med_bound and p95 < p95_bound, f"{frames}/30 s: median {med:.3f}, p95 {p95:.3f} deg"


def test_android_short_span_motion_agrees(android, android_calibration):
    """One Motion per 1/4 s window (span = the window, as for an exposure) gives the same errors."""
    shift, x = android_calibration
    err = short_span_errors(android, shift, x, 7)
    assert len(err) > 300
    med_bound, p95_bound = WINDOW_BOUNDS[7]
    assert np.median(err) < med_bound and np.percentile(err, 95) < p95_bound


def test_android_time_shift_and_axis_rotation_matter(android, android_calibration):
    shift, x = android_calibration
    for frames in (1, 7):
        ours = np.median(window_errors(android, shift, x, frames))
        no_shift = np.median(window_errors(android, 0.0, x, frames))
        identity = np.median(window_errors(android, shift, None, frames))
        assert no_shift > 1.7 * ours, (frames, ours, no_shift)  # measured 2.2x (1/30 s), 2.7x (7/30 s)
        assert identity > 5.0 * ours, (frames, ours, identity)  # measured 9x, 27x
