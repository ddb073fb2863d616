"""Camera motion from inertial data: smoothing splines, orientation on SO(3), translation.

Convention:
    ``R(t)`` is the orientation of the camera at ``t`` relative to ``t0`` (its columns are the
    camera axes at ``t`` written in the ``t0`` camera frame), solving ``dR/dt = R [w_cam]x`` with
    ``R(t0) = I``, where ``w_cam = gyro_scale * cam_R_imu @ w_imu`` is the body angular velocity. ``c(t)`` is
    the camera centre at ``t`` in the ``t0`` frame, metres. A static point with ``t0``-camera
    coordinates ``X0`` is seen at ``X_t = R(t)^T (X0 - c(t))``. Everything here is float64.

References:
    Iserles, Munthe-Kaas, Norsett, Zanna, "Lie-group methods", Acta Numerica 2000 (the
    fourth-order Magnus step used by the ``"so3"`` integrator).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np
from scipy.interpolate import UnivariateSpline

from .._check import as_float64_array, check_choice, format_time
from ..errors import ExposureError, InputValueError, TorchDeblurWarning
from ..imu import STANDARD_GRAVITY
from .rotation import cumulative_product, hat, rotvec_to_matrix

INTEGRATORS = ("so3", "seed")
INITIAL_VELOCITY = ("zero", "zero-mean")
MAX_SUBSTEPS = 1_000_000
"""Most integration substeps one :meth:`Motion.trajectory` call takes (about 0.5 GB at the peak):
30 s at 200 Hz needs 24,000; beyond the limit the exposure is refused instead of exhausting memory."""
SUBSTEP_INTERVAL_FRACTION = 0.25
"""Longest integration substep, in IMU sample intervals: the splines vary on the scale of one."""
SUBSTEP_ANGLE = 0.02
"""Longest integration substep, radians: the fourth-order Magnus step errs on the order of angle^5 (3e-9)."""
SPLINE_BREAKDOWN = 1e3
"""A spline whose B-spline coefficients exceed this many times the largest sample has broken down
(on real and jittered logs they stay within 25x)."""
SPLINE_MARGIN = 5
"""Samples beyond each end of the span that the splines are also fitted to (room for a cubic to settle)."""
FIT_TOLERANCE = 1e-9
"""An interpolating spline must reproduce its samples to this: squared residual over ``N + sum(y^2)``."""
TIME_SLACK = 1e-9
"""Relative: times this close outside the motion's span are rounding, not a request outside it."""
_SQRT3 = math.sqrt(3.0)
_TINY = np.finfo(np.float64).tiny


class _Spline3:
    """Three smoothing splines (one per axis) through ``(t, values)``, evaluated as ``(N, 3)``.

    Fewer than four samples lower the spline degree (one sample: a constant).
    """

    def __init__(self, t: np.ndarray, values: np.ndarray, s: float, name: str = "gyro"):
        self.degree = min(3, len(t) - 1)
        if self.degree == 0:
            self._const = values[0].copy()
            self._splines = None
            return
        self._splines = self._fit(t, values, s)
        if self._splines is None and s > 0:
            warnings.warn(
                f"the {name} smoothing spline (s = {s:g}) broke down over {t[-1] - t[0]:.6g} s of the log (it overshoots the "
                f"samples {SPLINE_BREAKDOWN:g}-fold); the interpolating spline (s = 0) is used there instead",
                TorchDeblurWarning,
                stacklevel=4,
            )
            self._splines = self._fit(t, values, 0.0)
        if self._splines is None:
            dt = np.diff(t)
            i = int(np.argmin(dt))
            raise InputValueError(
                f"the {name} spline could not be fitted through the log's samples (NaN, missing its own samples "
                f"or overshooting them {SPLINE_BREAKDOWN:g}-fold): two samples {float(t[i] - t[0])!r} s into the fitted "
                f"stretch are {dt[i]:.3g} s apart against a median interval of {np.median(dt):.3g} s; "
                "drop or merge near-duplicate timestamps"
            )

    def _fit(self, t: np.ndarray, values: np.ndarray, s: float):
        """The three splines, or ``None`` where FITPACK broke down.

        It breaks down where samples lie far closer together than the others, and now and then
        with smoothing (``s > 0``) on real logs: NaN, an "interpolating" (``s = 0``) spline that
        misses its own samples, or one that passes near them and overshoots by orders of
        magnitude in between. A B-spline lies within the range of its coefficients: on real and
        jittered logs they stay within 25x the largest sample, so :data:`SPLINE_BREAKDOWN` (1000x) is
        taken as a breakdown.
        (With ``s > 0`` FITPACK may also stop short of the residual ``s``, harmlessly: not checked.)
        """
        scale = SPLINE_BREAKDOWN * max(float(np.max(np.abs(values))), 1e-6)  # 1e-6: a still log (rad/s, m/s²)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # FITPACK's own warnings: judged by the checks below
            splines = [UnivariateSpline(t, values[:, i], k=self.degree, s=s) for i in range(3)]
            for sp, y in zip(splines, values.T):
                fitted = sp(t)
                coeffs = sp.get_coeffs()
                if not (np.isfinite(coeffs).all() and np.isfinite(fitted).all() and float(np.max(np.abs(coeffs))) <= scale):
                    return None
                if s == 0 and float(np.sum((fitted - y) ** 2)) > FIT_TOLERANCE * (len(t) + float(np.sum(y * y))):
                    return None
        return splines

    def __call__(self, t: np.ndarray, shift: Optional[np.ndarray] = None) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        if self._splines is None:
            return np.broadcast_to(self._const, t.shape + (3,)).copy()
        shift = np.zeros(3) if shift is None else shift
        return np.stack([sp(t + dt) for sp, dt in zip(self._splines, shift)], axis=-1)

    def antiderivative(self, t: np.ndarray, t0: float) -> np.ndarray:
        """``integral_{t0}^{t}`` of each axis, ``(N, 3)``."""
        t = np.asarray(t, dtype=np.float64)
        if self._splines is None:
            return np.outer(t - t0, self._const)
        out = []
        for sp in self._splines:
            anti = sp.antiderivative()
            out.append(anti(t) - anti(t0))
        return np.stack(out, axis=-1)


@dataclass(frozen=True)
class Trajectory:
    """Camera pose at a set of times, relative to the first.

    Attributes:
        times: ``(S,)`` seconds on the IMU log's clock; ``t0 = times[0]``.
        rotations: ``(S, 3, 3)`` ``R(t)`` (camera at ``t`` in the ``t0`` frame).
        positions: ``(S, 3)`` ``c(t)`` metres in the ``t0`` frame, or ``None`` (rotation only).
    """

    times: np.ndarray
    rotations: np.ndarray
    positions: Optional[np.ndarray] = None


def _finite(traj: Trajectory) -> Trajectory:
    """``traj`` if its poses are finite, else an :class:`InputValueError` (never NaN passed on)."""
    if not np.isfinite(traj.rotations).all() or (traj.positions is not None and not np.isfinite(traj.positions).all()):
        raise InputValueError(
            f"the camera motion over [{format_time(traj.times[0])}, {format_time(traj.times[-1])}] s is not finite (NaN/Inf pose): the "
            "log's values or sample times make the integration overflow"
        )
    return traj


class Motion:
    """Continuous camera motion over a time span of an IMU log.

    Fits smoothing splines to the gyro (and, when translation is wanted, the linear
    acceleration) in the camera frame, once, over ``span`` plus a few samples either side;
    :meth:`trajectory` then integrates them at any times inside the span.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog`.
        camera: :class:`~torchdeblur.camera.Camera` (``cam_R_imu``, ``gyro_scale`` and the spline
            smoothing).
        span: ``(t_a, t_b)`` on the log's clock that later calls stay inside.
        translation: also fit the accelerometer (needs ``log.accel``).
        gyro_bias: ``(3,)`` rad/s in the IMU frame, subtracted from the gyro (see
            :func:`estimate_gyro_bias`); ``None`` = no correction.
        gyro_time_shift: ``(3,)`` seconds by which each camera-frame gyro axis is read late
            (PSF timing noise); ``None`` = none.
        gyro_smoothing, accel_smoothing: override the camera's spline smoothing factors.

    Raises:
        ExposureError: ``span`` is not inside the log or crosses a gap.
        InputValueError: translation requested without accelerometer data.
    """

    def __init__(
        self,
        log,
        camera,
        span: Tuple[float, float],
        *,
        translation: bool = False,
        gyro_bias: Optional[Sequence[float]] = None,
        gyro_time_shift: Optional[Sequence[float]] = None,
        gyro_smoothing: Optional[float] = None,
        accel_smoothing: Optional[float] = None,
    ):
        t_a, t_b = float(span[0]), float(span[1])
        log.require_span(t_a, t_b, name="exposure")
        self.span = (t_a, t_b)
        # the splines run on the log's elapsed seconds (full precision on a clock far from zero)
        self._base = log.time_base
        t = log.elapsed
        e_a, e_b = log.elapsed_at([t_a, t_b])
        lo = max(int(np.searchsorted(t, e_a, side="right")) - SPLINE_MARGIN, 0)
        hi = min(int(np.searchsorted(t, e_b, side="left")) + SPLINE_MARGIN, len(t))
        sl = slice(lo, hi)
        self.sample_dt = float(np.median(np.diff(t))) if len(t) > 1 else math.inf
        rot = camera.cam_R_imu
        gyro = log.gyro[sl]
        if gyro_bias is not None:
            gyro = gyro - as_float64_array(gyro_bias, "gyro_bias", ndim=1)
        s_gyro = camera.gyro_smoothing if gyro_smoothing is None else gyro_smoothing
        self._gyro = _Spline3(t[sl], camera.gyro_scale * gyro @ rot.T, s_gyro)
        self._shift = None if gyro_time_shift is None else as_float64_array(gyro_time_shift, "gyro_time_shift", ndim=1)
        self.max_rate = camera.gyro_scale * float(np.linalg.norm(gyro, axis=1).max())
        self._accel = None
        self.gravity_estimated = False
        if translation:
            if log.accel is None:
                raise InputValueError("translation needs `log.accel`, got a log without accelerometer data")
            if log.gravity is not None:
                lin = log.accel[sl] - STANDARD_GRAVITY * log.gravity[sl]
            else:
                lin = log.accel[sl]
                self.gravity_estimated = True
            s_acc = camera.accel_smoothing if accel_smoothing is None else accel_smoothing
            self._accel = _Spline3(t[sl], lin @ rot.T, s_acc, "accelerometer")

    def covers(self, span: Tuple[float, float], translation: bool = False) -> bool:
        """Whether this motion serves ``span`` (the log's clock) without being built again: the span
        lies inside its own and, with ``translation``, it fitted the accelerometer."""
        a, b = self.span
        return a <= span[0] and span[1] <= b and (self._accel is not None or not translation)

    def angular_velocity(self, t: np.ndarray) -> np.ndarray:
        """Camera-frame angular velocity ``(N, 3)`` rad/s at times ``t`` (the log's clock; spline)."""
        return self._gyro(np.asarray(t, dtype=np.float64) - self._base, self._shift)

    def _check_times(self, times) -> np.ndarray:
        times = as_float64_array(times, "times", ndim=1)
        if len(times) == 0:
            raise InputValueError("`times` must hold at least one time, got none")
        if np.any(np.diff(times) < 0):
            raise InputValueError("`times` must be sorted in increasing order")
        a, b = self.span
        slack = TIME_SLACK * max(1.0, abs(a), abs(b))
        if times[0] < a - slack or times[-1] > b + slack:
            raise ExposureError(
                f"`times` [{format_time(times[0])}, {format_time(times[-1])}] s must lie inside the motion's span "
                f"[{format_time(a)}, {format_time(b)}] s"
            )
        return times

    def _fine_grid(self, times: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Substeps between consecutive ``times`` (elapsed seconds): starts, lengths, and the index of each time."""
        gaps = np.diff(times)
        h_max = min(self.sample_dt * SUBSTEP_INTERVAL_FRACTION, SUBSTEP_ANGLE / max(self.max_rate, _TINY),
                    max(gaps.max(initial=0.0), _TINY))
        with np.errstate(over="ignore", invalid="ignore"):
            wanted = np.where(gaps > 0, np.ceil(gaps / h_max), 0.0)
        total = float(wanted.sum())
        if not total <= MAX_SUBSTEPS:
            raise InputValueError(
                f"integrating the motion over {times[-1] - times[0]:.6g} s needs {total:.3g} substeps (limit "
                f"MAX_SUBSTEPS = {MAX_SUBSTEPS:.3g}; each at most a quarter IMU interval and {SUBSTEP_ANGLE} rad): the camera turns "
                f"at up to {self.max_rate:.3g} rad/s over {times[-1] - times[0]:.3g} s; shorten the exposure"
            )
        counts = wanted.astype(np.int64)
        lengths = np.repeat(np.where(counts > 0, gaps / np.maximum(counts, 1), 0.0), counts)
        starts = np.repeat(times[:-1], counts) + lengths * (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
        index = np.concatenate([[0], np.cumsum(counts)])
        return starts, lengths, index

    def trajectory(
        self,
        times,
        *,
        integrator: str = "so3",
        translation: bool = False,
        initial_velocity: str = "zero",
    ) -> Trajectory:
        """Pose of the camera at ``times`` relative to ``times[0]``.

        Args:
            times: ``(S,)`` increasing, seconds on the log's clock, inside ``span``.
            integrator: ``"so3"`` (default): a fourth-order Magnus step per substep on SO(3)
                (``R <- R exp([phi]x)`` with ``phi = h/2 (w1 + w2) + sqrt(3)/12 h^2 w1 x w2`` at
                the two Gauss points), substeps of at most a quarter IMU interval and 0.02 rad
                (:data:`SUBSTEP_INTERVAL_FRACTION`, :data:`SUBSTEP_ANGLE`), so it stays on SO(3) at
                any rate. ``"seed"``: the thesis' way, each axis
                integrated alone (``theta_i = integral w_i``) and the three elemental rotations
                multiplied, ``Rx(theta_x) Ry(theta_y) Rz(theta_z)``; exact only for rotation
                about one axis. (The thesis' printed code also labels its z-rotation "x"; that
                slip is not reproduced.)
            translation: also integrate the linear acceleration twice (the motion must have
                been built with ``translation=True``).
            initial_velocity: ``"zero"``: the camera is at rest at ``times[0]`` (v = 0), the
                usual hand-held assumption over a short exposure. ``"zero-mean"``: the mean
                velocity over ``times`` is zero (the camera shakes about a fixed point), which
                removes the linear drift an unknown start velocity would cause.

        Returns:
            :class:`Trajectory`.

        Convention:
            Without a gravity channel the gravity in the ``t0`` frame is taken as the
            time-average of the rotated acceleration over ``times`` (it is constant in that
            frame); this also removes the mean true acceleration over the window.
        """
        check_choice(integrator, INTEGRATORS, "integrator")
        check_choice(initial_velocity, INITIAL_VELOCITY, "initial_velocity")
        times = self._check_times(times)
        if len(times) == 1:
            pos = np.zeros((1, 3)) if translation else None
            return Trajectory(times, np.eye(3)[None].copy(), pos)
        elapsed = times - self._base
        if integrator == "seed":
            theta = self._gyro.antiderivative(elapsed, elapsed[0]) if self._shift is None else self._seed_angles(elapsed)
            z, o = np.zeros(len(times)), np.ones(len(times))
            c, s = np.cos(theta), np.sin(theta)
            rx = np.stack([np.stack([o, z, z], -1), np.stack([z, c[:, 0], -s[:, 0]], -1), np.stack([z, s[:, 0], c[:, 0]], -1)], -2)
            ry = np.stack([np.stack([c[:, 1], z, s[:, 1]], -1), np.stack([z, o, z], -1), np.stack([-s[:, 1], z, c[:, 1]], -1)], -2)
            rz = np.stack([np.stack([c[:, 2], -s[:, 2], z], -1), np.stack([s[:, 2], c[:, 2], z], -1), np.stack([z, z, o], -1)], -2)
            rotations = rx @ ry @ rz
            if not translation:
                return _finite(Trajectory(times, rotations))
        starts, lengths, index = self._fine_grid(elapsed)
        h = lengths[:, None]
        w1 = self._gyro(starts + lengths * (0.5 - _SQRT3 / 6.0), self._shift)
        w2 = self._gyro(starts + lengths * (0.5 + _SQRT3 / 6.0), self._shift)
        phi = 0.5 * h * (w1 + w2) + (_SQRT3 / 12.0) * h * h * np.cross(w1, w2)
        fine_r = np.concatenate([np.eye(3)[None], cumulative_product(rotvec_to_matrix(phi))])
        if integrator == "so3":
            rotations = fine_r[index]
        if not translation:
            return _finite(Trajectory(times, rotations))
        return _finite(Trajectory(times, rotations, self._positions(starts, lengths, fine_r, index, initial_velocity)))

    def orientations(self, times) -> np.ndarray:
        """``(..., 3, 3)`` camera orientations at ``times`` (any shape and order, seconds on the log's
        clock, inside ``span``), all relative to the start of the span: :meth:`trajectory`'s
        rotations of the sorted times, put back in their order.

        Example:
            >>> from torchdeblur.imu import ImuLog
            >>> from torchdeblur.motion.camera import Camera
            >>> log = ImuLog(time=np.arange(11) * 0.01, gyro=np.tile([0.0, 0.0, 1.0], (11, 1)))
            >>> r = Motion(log, Camera(5.1, 0.0017, (37, 53)), (0.0, 0.1)).orientations(np.array([[0.05, 0.0], [0.02, 0.05]]))
            >>> r.shape, bool(np.allclose(r[0, 1], np.eye(3))), bool(np.allclose(r[0, 0], r[1, 1]))
            ((2, 2, 3, 3), True, True)
        """
        flat = np.asarray(times, dtype=np.float64).ravel()
        order = np.argsort(flat, kind="stable")
        rot = np.empty((flat.size, 3, 3))
        rot[order] = self.trajectory(np.r_[self.span[0], flat[order]]).rotations[1:]
        return rot.reshape(np.shape(times) + (3, 3))

    def _seed_angles(self, elapsed: np.ndarray) -> np.ndarray:
        """Per-axis integrated angles with each axis read late by its own time shift (elapsed seconds)."""
        starts, lengths, index = self._fine_grid(elapsed)
        w = self._gyro(starts + 0.5 * lengths, self._shift)
        return np.concatenate([np.zeros((1, 3)), np.cumsum(w * lengths[:, None], axis=0)])[index]

    def _positions(self, starts, lengths, fine_r, index, initial_velocity) -> np.ndarray:
        if self._accel is None:
            raise InputValueError("translation was not prepared: build the Motion with translation=True")
        if starts.size == 0:  # every time equal: no motion between them
            return np.zeros((len(index), 3))
        grid = np.concatenate([starts, [starts[-1] + lengths[-1]]])
        acc = np.einsum("nij,nj->ni", fine_r, self._accel(grid))  # in the t0 frame
        if self.gravity_estimated:
            mid = 0.5 * (acc[1:] + acc[:-1])
            acc = acc - (mid * lengths[:, None]).sum(0) / lengths.sum()
        vel = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (acc[1:] + acc[:-1]) * lengths[:, None], axis=0)])
        if initial_velocity == "zero-mean":
            mean_v = (0.5 * (vel[1:] + vel[:-1]) * lengths[:, None]).sum(0) / lengths.sum()
            vel = vel - mean_v
        pos = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * lengths[:, None], axis=0)])
        return pos[index]


def estimate_gyro_bias(log, still: Tuple[float, float]) -> np.ndarray:
    """Gyro bias ``(3,)`` rad/s, IMU frame: the mean gyro over a still interval of the log.

    Warns when the interval does not look still (standard deviation above 0.05 rad/s).

    Raises:
        ExposureError: fewer than two samples inside ``still``.
    """
    a, b = float(still[0]), float(still[1])
    inside = (log.time >= a) & (log.time <= b)
    if inside.sum() < 2:
        raise ExposureError(f"`still` interval [{a}, {b}] s holds {int(inside.sum())} gyro sample(s); need at least 2")
    w = log.gyro[inside]
    if float(w.std(axis=0).max()) > 0.05:
        warnings.warn(
            f"`still` interval [{a}, {b}] s does not look still (gyro std up to {w.std(axis=0).max():.3g} rad/s)",
            TorchDeblurWarning,
            stacklevel=2,
        )
    return w.mean(axis=0)


def homography_matrices(K: np.ndarray, trajectory: Trajectory, distance: Optional[float], normal=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``H(t) = K R(t)^T (I - c(t) n^T / d) K^-1`` for each pose, ``(S, 3, 3)`` float64.

    With ``distance=None`` (or no positions) it is ``K R(t)^T K^-1``: rotation only.
    """
    rt = np.swapaxes(trajectory.rotations, -1, -2)
    k_inv = np.linalg.inv(K)
    if distance is None or trajectory.positions is None:
        return K @ rt @ k_inv
    n = as_float64_array(normal, "normal", ndim=1)
    if n.shape != (3,) or np.linalg.norm(n) == 0:
        raise InputValueError(f"`normal` must be a non-zero 3-vector, got {n}")
    n = n / np.linalg.norm(n)
    plane = np.eye(3) - trajectory.positions[:, :, None] * n[None, None, :] / float(distance)
    return K @ rt @ plane @ k_inv


__all__ = ["Motion", "Trajectory", "estimate_gyro_bias", "homography_matrices", "STANDARD_GRAVITY", "hat"]
