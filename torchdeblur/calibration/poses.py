"""Calibration from camera poses of another source (structure-from-motion, ARKit).

Relative rotations over 0.2-0.5 s windows against the gyro's, after a time shift from the
correlation of the angular speeds and the IMU-to-camera rotation from Wahba's problem (Kabsch).

Convention:
    Poses are ``world_R_cam`` (columns = the camera's axes in a fixed world frame), so
    ``poses[i]^T poses[j]`` is the camera's rotation ``R`` from ``i`` to ``j`` in DESIGN section 3's sense.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from typing import Tuple

import numpy as np

from .._check import as_float64_array, check_increasing, format_time
from ..motion.camera import Camera
from ..errors import CalibrationError, ExposureError, InputValueError, ShapeError, TorchDeblurWarning
from ..motion.motion import Motion
from .fit import IMPROVEMENT, SCAN_STEP, _check_determined, _covariance, _Params, _point_rms, _soft_l1, _solve
from .result import Calibration, _result
from ..motion.rotation import matrix_to_rotvec, rotation_angle


POSE_WINDOW = (0.2, 0.5)
"""Durations, seconds, of the pose windows compared with the gyro (as the oracle script)."""



SOFT_L1_SCALE_RAD = math.radians(0.5)
"""The same for pose residuals, radians."""



# ----------------------------------------------------------------------------------------------
# poses
# ----------------------------------------------------------------------------------------------


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Proper rotation ``X`` minimising ``sum |b_k - X a_k|^2`` (Wahba's problem)."""
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T



class _PoseModel:
    """Gyro against pose relative rotations over windows of :data:`POSE_WINDOW` seconds."""

    def __init__(self, log, poses: np.ndarray, pose_times: np.ndarray):
        self.log, self.poses, self.times = log, poses, pose_times
        dt = float(np.median(np.diff(pose_times)))
        lo, hi = (max(1, int(round(w / dt))) for w in POSE_WINDOW)
        self.lengths = range(lo, max(lo, hi) + 1)

    def pairs(self, keep: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        idx = np.flatnonzero(keep)
        i = np.concatenate([np.arange(len(idx) - k) for k in self.lengths if k < len(idx)] or [np.zeros(0, int)])
        j = np.concatenate([np.arange(k, len(idx)) for k in self.lengths if k < len(idx)] or [np.zeros(0, int)])
        return idx[i], idx[j]

    def keep(self, offset: float) -> np.ndarray:
        tq = self.times + offset
        return (tq >= self.log.time[0]) & (tq <= self.log.time[-1])

    def gyro_rotations(self, camera: Camera, keep: np.ndarray) -> np.ndarray:
        tq = self.times[keep] + camera.time_offset
        motion = Motion(self.log, camera, (float(tq[0]), float(tq[-1])))
        out = np.full((len(self.times), 3, 3), np.nan)
        out[keep] = motion.trajectory(tq).rotations
        return out

    def residuals(self, camera: Camera, keep: np.ndarray) -> np.ndarray:
        """``(P * 3,)`` rotation vectors, radians, of ``R_pose_ij^T R_gyro_ij`` over the windows."""
        r = self.gyro_rotations(camera, keep)
        i, j = self.pairs(keep)
        vis = np.swapaxes(self.poses[i], 1, 2) @ self.poses[j]
        gyro = np.swapaxes(r[i], 1, 2) @ r[j]
        return matrix_to_rotvec(np.swapaxes(vis, 1, 2) @ gyro).ravel()

    def speed_shift(self, offsets: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Correlation of gyro and pose angular speed at each offset (rotation- and scale-invariant)."""
        tp, r = self.times, self.poses
        speed_vis = rotation_angle(np.swapaxes(r[:-1], 1, 2) @ r[1:]) / np.diff(tp)
        mid = 0.5 * (tp[1:] + tp[:-1])
        speed = np.linalg.norm(self.log.gyro, axis=1)
        corr = np.full(len(offsets), np.nan)
        for k, s in enumerate(offsets):
            inside = (mid + s >= self.log.time[0]) & (mid + s <= self.log.time[-1])
            if inside.sum() > 3:
                corr[k] = np.corrcoef(np.interp(mid[inside] + s, self.log.time, speed), speed_vis[inside])[0, 1]
        return offsets, corr

    def axis_fit(self, camera: Camera, offset: float) -> Tuple[np.ndarray, float]:
        """``(X, rms rad)``: the IMU-to-camera rotation from Kabsch on the windows' rotation vectors."""
        keep = self.keep(offset)
        imu = replace(camera, cam_R_imu=None, time_offset=offset)
        r = self.gyro_rotations(imu, keep)
        i, j = self.pairs(keep)
        a = matrix_to_rotvec(np.swapaxes(r[i], 1, 2) @ r[j])
        b = matrix_to_rotvec(np.swapaxes(self.poses[i], 1, 2) @ self.poses[j])
        x = _kabsch(a, b)
        return x, float(np.sqrt(np.mean(np.sum((b - a @ x.T) ** 2, axis=1))))



def _fit_poses(log, camera, poses, pose_times, fit, search) -> Calibration:
    r = as_float64_array(poses, "poses", ndim=3)
    if r.shape[1:] != (3, 3):
        raise ShapeError(f"`poses` must have shape (M, 3, 3) (world_R_cam rotations), got {r.shape}")
    if len(r) < 2:
        raise CalibrationError(f"`poses` must hold at least two orientations, got {len(r)}")
    err = np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max()
    if err > 1e-5 or (np.linalg.det(r) < 0).any():
        raise InputValueError(f"`poses` must be proper rotations (orthonormal, determinant +1), got a deviation of {err:.3g}")
    if pose_times is None:
        raise InputValueError("`pose_times` must be given with `poses`, seconds on the camera clock")
    t = as_float64_array(pose_times, "pose_times", ndim=1)
    if t.shape != (len(r),):
        raise ShapeError(f"`pose_times` must have shape (M,) = ({len(r)},), got {t.shape}")
    check_increasing(t, "pose_times")
    model = _PoseModel(log, r, t)
    if model.keep(camera.time_offset).sum() < max(model.lengths) + 2:
        raise ExposureError(
            f"`pose_times` with time_offset {camera.time_offset:.6g} s lie at [{format_time(t[0] + camera.time_offset)}, "
            f"{format_time(t[-1] + camera.time_offset)}] s, not enough of them inside the log [{format_time(log.time[0])}, "
            f"{format_time(log.time[-1])}] s: {int(model.keep(camera.time_offset).sum())} of {len(t)}, and the windows of up "
            f"to {POSE_WINDOW[1]:g} s need {max(model.lengths) + 2}"
        )
    f = camera.focal_px
    offsets, corr = model.speed_shift(camera.time_offset + np.arange(-search, search + SCAN_STEP / 2, SCAN_STEP))
    if not np.isfinite(corr).any():
        raise CalibrationError("the pose angular speed does not vary: `time_offset` cannot be determined (no rotation)")
    coarse = float(offsets[int(np.nanargmax(corr))]) if "time_offset" in fit else camera.time_offset
    base_R = camera.cam_R_imu
    if "cam_R_imu" in fit:
        base_R = model.axis_fit(camera, coarse)[0]
    start = replace(camera, time_offset=coarse, cam_R_imu=base_R)
    params = _Params(start, fit, base_R)
    keep = model.keep(coarse) & model.keep(coarse - 0.05) & model.keep(coarse + 0.05)
    if not keep.all():
        out = np.flatnonzero(~keep)
        listed = ", ".join(map(str, out[:10])) + (f" ... ({len(out)} in all)" if len(out) > 10 else "")
        warnings.warn(f"pose(s) {listed} of {len(t)} lie outside the IMU log [{format_time(log.time[0])}, "
                      f"{format_time(log.time[-1])}] s within +-50 ms of the offset found ({coarse * 1e3:.1f} ms) and are "
                      "left out of the fit", TorchDeblurWarning, stacklevel=3)

    def fun(x):
        return model.residuals(params.camera_at(x), keep) * f

    r_init = model.residuals(camera, keep) * f
    x_start = params.x0()
    motion = np.degrees(np.median(rotation_angle(np.swapaxes(r[:-1], 1, 2) @ r[1:])))
    _check_determined(fun, params, x_start, "poses", f"the poses turn by {motion:.3g} deg (median) from one to the next")
    res = _solve(fun, params, x_start, SOFT_L1_SCALE_RAD * f)
    fitted_cam = params.camera_at(res.x)
    after_r = fun(res.x)
    cov = _covariance(res, res.fun.size - res.x.size)
    improved = _soft_l1(after_r, SOFT_L1_SCALE_RAD * f) < (1 - IMPROVEMENT) * _soft_l1(r_init, SOFT_L1_SCALE_RAD * f)
    i, j = model.pairs(keep)
    order = np.cumsum(keep) - 1  # index among the kept poses
    angle = {name: rotation_angle(np.swapaxes(g[i], 1, 2) @ g[j]) * f for name, g in
             (("measured", r), ("before", model.gyro_rotations(camera, keep)), ("after", model.gyro_rotations(fitted_cam, keep)))}
    table = []
    for k in model.lengths:  # one row per window length, in poses: "i" = 0, "j" = the length
        sel = (order[j] - order[i]) == k
        if not sel.any():
            continue
        e0, e1 = (np.linalg.norm(v.reshape(-1, 3)[sel], axis=1) for v in (r_init, after_r))
        table.append({
            "i": 0, "j": k, "matches": int(sel.sum()),
            "measured_px": float(np.median(angle["measured"][sel])),
            "predicted_before_px": float(np.median(angle["before"][sel])),
            "predicted_after_px": float(np.median(angle["after"][sel])),
            "residual_before_px": float(np.sqrt(np.mean(e0 ** 2))),
            "residual_after_px": float(np.sqrt(np.mean(e1 ** 2))),
            "skipped": None,
        })
    scan = (offsets, np.array([np.nan if not np.isfinite(c) else 1.0 - c for c in corr]))
    cal = _result(camera, fitted_cam, params, res, cov, _point_rms(r_init, 3), _point_rms(after_r, 3), improved, table,
                  scan, "poses", {"speed_correlation": float(np.nanmax(corr)), "coarse_offset": coarse,
                                  "windows": int(len(i))})
    return cal


__all__ = ["POSE_WINDOW", "SOFT_L1_SCALE_RAD"]
