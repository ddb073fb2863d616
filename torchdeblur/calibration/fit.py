"""The calibration's parameters and the robust least squares every source of observations shares.

:data:`PARAMETERS` are what :func:`~torchdeblur.calibrate` can fit; :class:`_Params` maps them to one
vector in :data:`UNIT` units and back to a camera; :func:`_solve` runs the soft-L1 fit and
:func:`_check_determined` refuses a parameter the observations cannot pin down.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Dict, Optional, Tuple

import numpy as np
from scipy.optimize import least_squares

from ..motion.camera import Camera
from ..errors import CalibrationError, ExposureError, InputValueError
from ..motion.rotation import rotvec_to_matrix


PARAMETERS = ("time_offset", "readout_time", "gyro_scale", "cam_R_imu")
"""What :func:`calibrate` can fit."""



FRAME_FIT = ("time_offset", "readout_time", "gyro_scale")



POSE_FIT = ("time_offset", "gyro_scale", "cam_R_imu")
"""The default ``fit`` for frames and for poses (poses hold no row timing: no readout)."""



UNIT = {"time_offset": 1e-3, "readout_time": 1e-3, "gyro_scale": 1e-2, "cam_R_imu": 1e-3}
"""The change of each parameter the fit works in and the determinability test probes: 1 ms, 1 ms,
1 %, 1 mrad."""



MIN_SENSITIVITY_PX = 0.1
"""A parameter whose unit change (:data:`UNIT`) moves the predictions by less than this (pixels,
the norm over every residual: a few hundred matches pin down a change each moves by 0.01 px)
cannot be determined from the observations."""



JACOBIAN_STEP = 0.01
"""Finite-difference step of the fits' Jacobians, in :data:`UNIT` units (10 us, 0.01 %, 10 urad)."""



INLIER_MADS = 4.0
INLIER_FLOOR_PX = 3.0
"""A match is an inlier where its residual is below ``median + INLIER_MADS * 1.4826 * MAD`` of all
the residuals, or below ``INLIER_FLOOR_PX`` pixels."""



IMPROVEMENT = 1e-3
"""A fit must lower the robust cost by this fraction to replace the input values (a refit of a
fitted camera moves by round-off and noise only)."""



# ----------------------------------------------------------------------------------------------
# parameters
# ----------------------------------------------------------------------------------------------


def _check_fit(fit, default: Tuple[str, ...], source: str) -> Tuple[str, ...]:
    if fit is None:
        return default
    if isinstance(fit, str):
        fit = (fit,)
    fit = tuple(fit)
    unknown = [f for f in fit if f not in PARAMETERS]
    if unknown or not fit or len(set(fit)) != len(fit):
        raise InputValueError(f"`fit` must name distinct parameters among {PARAMETERS}, got {fit!r}")
    if source == "poses" and "readout_time" in fit:
        raise CalibrationError(
            "`fit` asks for readout_time, which poses cannot determine (one orientation per frame, no row "
            f"timing): fit it from frames, or pass fit without it (e.g. {POSE_FIT})"
        )
    return tuple(p for p in PARAMETERS if p in fit)



def _size(name: str) -> int:
    return 3 if name == "cam_R_imu" else 1



class _Params:
    """The fitted parameters as one vector in :data:`UNIT` units, and back to a camera.

    With both ``time_offset`` and ``readout_time`` fitted, the vector holds the offset of the
    *middle* row, ``time_offset + readout_time / 2``, instead of the first row's: the two are
    otherwise strongly correlated (a later start and a shorter readout look alike at mid-frame),
    and the fit started at readout 0 stalls against that bound.
    """

    def __init__(self, camera: Camera, fit: Tuple[str, ...], base_R: Optional[np.ndarray] = None):
        self.camera, self.fit = camera, fit
        self.base_R = camera.cam_R_imu if base_R is None else base_R
        self.centred = "time_offset" in fit and "readout_time" in fit
        # the linear map from the vector to the natural values (time_offset's row mixes in the readout)
        n = sum(_size(f) for f in fit)
        self.to_natural = np.eye(n)
        if self.centred:
            self.to_natural[0, fit.index("readout_time")] = -0.5

    def x0(self) -> np.ndarray:
        out = []
        for name in self.fit:
            out += [0.0] * 3 if name == "cam_R_imu" else [getattr(self.camera, name) / UNIT[name]]
        x = np.array(out)
        return np.linalg.solve(self.to_natural, x)

    def bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        lo = []
        for name in self.fit:
            lo += {"readout_time": [0.0], "gyro_scale": [1e-3 / UNIT["gyro_scale"]]}.get(name, [-np.inf] * _size(name))
        return np.array(lo), np.full(len(lo), np.inf)

    def split(self, x: np.ndarray) -> Dict[str, np.ndarray]:
        out, k = {}, 0
        for name in self.fit:
            out[name] = x[k:k + _size(name)]
            k += _size(name)
        return out

    def camera_at(self, x: np.ndarray) -> Camera:
        changes = {}
        for name, v in self.split(self.to_natural @ x).items():
            if name == "cam_R_imu":
                changes[name] = rotvec_to_matrix(v * UNIT[name]) @ self.base_R
            else:
                changes[name] = float(v[0]) * UNIT[name]
        return replace(self.camera, **changes)

    def with_first_row_offset(self, x: np.ndarray, offset: float) -> np.ndarray:
        """``x`` with the camera's first-row ``time_offset`` set to ``offset`` seconds."""
        nat = self.to_natural @ x
        nat[0] = offset / UNIT["time_offset"]
        return np.linalg.solve(self.to_natural, nat)

    def sigmas(self, cov: np.ndarray) -> Dict[str, object]:
        cov = self.to_natural @ cov @ self.to_natural.T
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
        return {name: (v * UNIT[name] if name == "cam_R_imu" else float(v[0]) * UNIT[name]) for name, v in self.split(sd).items()}



def _covariance(res, dof: int) -> np.ndarray:
    """Gauss-Newton covariance ``s^2 (J^T J)^-1`` of a robust fit (``res.jac`` carries the loss)."""
    j = res.jac
    s2 = 2.0 * res.cost / max(dof, 1)
    return s2 * np.linalg.pinv(j.T @ j)



def _point_rms(r: np.ndarray, dim: int = 2) -> float:
    """Rms length of the ``dim``-vectors in a flat residual vector: the ``(du, dv)`` prediction
    errors of frames (2), the rotation vectors of poses (3)."""
    return float(np.sqrt(np.mean(np.sum(r.reshape(-1, dim) ** 2, axis=1))))



def _soft_l1(r: np.ndarray, scale: float) -> float:
    z = (r / scale) ** 2
    return float(np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)) * scale ** 2)



def _check_determined(fun, params: _Params, x: np.ndarray, what: str, motion_note: str) -> None:
    """Raise :class:`CalibrationError` for a parameter whose unit change moves nothing."""
    r0 = fun(x)
    k = 0
    for name in params.fit:
        for _ in range(_size(name)):
            dx = np.zeros_like(x)
            dx[k] = 1.0
            moved = float(np.linalg.norm(fun(x + dx) - r0))
            if not moved >= MIN_SENSITIVITY_PX:
                unit = {"time_offset": "1 ms", "readout_time": "1 ms", "gyro_scale": "1 %", "cam_R_imu": "1 mrad"}[name]
                raise CalibrationError(
                    f"`{name}` cannot be determined from these {what}: a change of {unit} moves the predictions by "
                    f"{moved:.3g} px in all (norm over {r0.size} residuals; need MIN_SENSITIVITY_PX = {MIN_SENSITIVITY_PX}); {motion_note}. "
                    f"Leave {name} out of `fit` or record a burst with camera rotation"
                )
            k += 1



def _jacobian(fun, lower: np.ndarray, step: float = JACOBIAN_STEP):
    """A ``jac`` for ``least_squares``: central differences with the *absolute* ``step`` in the
    vector's units (:data:`UNIT`), forward ones within a step of a ``lower`` bound.

    scipy's relative steps (``diff_step`` times ``max(1, |x|)``, 1.5e-8 by default) fall to
    1.5e-8 ms = 1.5e-11 s for a time offset of 0: below float64's resolution of a clock at
    6.6e5 s (1.2e-10 s), so the column is exactly zero and the offset never moves (the real iPhone
    video's poses read 0.000 +- 0.000 ms that way).
    """
    def jac(x, *args):
        r0 = None
        cols = []
        for k in range(len(x)):
            dx = np.zeros_like(x)
            dx[k] = step
            if x[k] - step < lower[k]:
                r0 = fun(x) if r0 is None else r0
                cols.append((fun(x + dx) - r0) / step)
            else:
                cols.append((fun(x + dx) - fun(x - dx)) / (2 * step))
        return np.stack(cols, axis=1)
    return jac



def _solve(fun, params: _Params, x_start: np.ndarray, f_scale: float):
    """The soft-L1 fit of ``fun`` from ``x_start`` (rounded to 1e-6 units: a start of 1e-14 would
    make the first trust region 1e-14 wide), with :func:`_jacobian`."""
    lo, hi = params.bounds()
    x_start = np.clip(np.round(x_start, 6), lo, hi)
    try:
        return least_squares(fun, x_start, jac=_jacobian(fun, lo), loss="soft_l1", f_scale=f_scale, bounds=(lo, hi),
                             x_scale=1.0, max_nfev=100, ftol=1e-6, xtol=1e-6)
    except ExposureError as exc:
        raise CalibrationError(
            f"the fit moved the frames outside the log ({exc}); the log must cover the frames plus the time-offset search"
        ) from None



def _inliers(errors, k: float = INLIER_MADS, floor: float = INLIER_FLOOR_PX):
    """Per group (pair), ``(n_g,)`` bool: ``|error| < max(floor, median + k * 1.4826 * MAD)``, the
    median and MAD over every group's ``|error|`` (a pair whose matches are all wrong keeps none)."""
    e = np.abs(np.concatenate(errors)) if len(errors) else np.zeros(0)
    if e.size == 0:
        return [np.zeros(0, dtype=bool) for _ in errors]
    med = np.median(e)
    limit = max(floor, med + k * 1.4826 * np.median(np.abs(e - med)))
    return [np.abs(g) < limit for g in errors]



def _spread(n: int, count: int) -> np.ndarray:
    """At most ``count`` indices of ``range(n)``, evenly spread (matches come in grid order)."""
    return np.unique(np.linspace(0, n - 1, min(n, count)).round().astype(int)) if n else np.zeros(0, dtype=int)


SCAN_STEP = 0.002
"""Step of the coarse time-offset scan, seconds."""


__all__ = ["FRAME_FIT", "IMPROVEMENT", "INLIER_FLOOR_PX", "INLIER_MADS", "JACOBIAN_STEP", "MIN_SENSITIVITY_PX", "PARAMETERS", "POSE_FIT", "SCAN_STEP", "UNIT"]
