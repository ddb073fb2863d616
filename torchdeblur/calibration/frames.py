"""Camera-IMU calibration from the photos: time offset, rolling-shutter readout, gyro scale.

The gyro predicts how the image moves between two frames; the frames themselves show how it
moved. :func:`calibrate` fits the camera's ``time_offset``, ``readout_time``, ``gyro_scale``
(and optionally a small ``cam_R_imu`` correction) so that the two agree: a coarse scan of the
time offset, then a robust local least-squares fit (``scipy.optimize.least_squares``,
``loss="soft_l1"``), with a 1-sigma uncertainty per fitted value from its Jacobian (of the
match residuals, at the solution).

Observations, either:

* **frames** (a burst or video frames, blurred is the normal case): ORB feature matches between
  consecutive frames (scikit-image), filtered by a RANSAC homography and refined to sub-pixel
  accuracy by patch cross-correlation; each match is predicted through ``H_ij = K R_j^T R_i K^-1``
  per row (rolling shutter), at the centroid of the feature's blur over each exposure. Then a
  blur-invariant stage refines the fit: around each match, frame ``i`` blurred with frame ``j``'s
  predicted PSF against frame ``j`` blurred with frame ``i``'s. The position of a feature in a
  blurred frame is biased by the blur's shape: on 20 synthetic bursts with exposures up to
  30 ms, 9 met the targets (1 ms, 1 ms, 1 %) without this stage (scale errors up to 2.8 %) and
  19 with it, case 2 refused then for one pair with too few matches. Such a pair (fewer than
  :data:`MIN_MATCHES`) is now left out of the fit, with a warning and ``skipped`` in its row of
  :attr:`Calibration.pairs`, and the fit needs one usable pair: 20 of 20 met the targets,
  case 2 from 4 of its 5 pairs (``scripts/results/calibration_study.md``);
* **poses** (camera orientations from another source, e.g. structure-from-motion): relative
  rotations over 0.2-0.5 s windows against the gyro's, after a time shift from the correlation of
  the angular speeds and the IMU-to-camera rotation from Wahba's problem (Kabsch).

Convention:
    ``time_offset`` is added to camera times to find them on the log's clock, as in
    :class:`~torchdeblur.camera.Camera`. Poses are ``world_R_cam`` (columns = the camera's axes in
    a fixed world frame), so ``poses[i]^T poses[j]`` is the camera's rotation ``R`` from ``i`` to
    ``j`` in DESIGN section 3's sense.

References:
    Karpenko, Jacobs, Baek, Levoy, "Digital video stabilization and rolling shutter correction
    using gyroscopes", Stanford CSTR 2011-03 (time offset and readout from feature tracks).
    Rublee, Rabaud, Konolige, Bradski, "ORB: an efficient alternative to SIFT or SURF", ICCV 2011.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from scipy.optimize import least_squares

from .._check import as_float64_array, check_increasing, check_positive, format_time
from ..motion.camera import Camera
from .exif import exif_frame_times
from ..errors import CalibrationError, ExposureError, InputTypeError, InputValueError, ShapeError, TorchDeblurWarning
from ..motion.motion import Motion
from ..motion.rotation import matrix_to_rotvec, rotation_angle, rotvec_to_matrix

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
MIN_MATCHES = 12
"""Fewest RANSAC-inlier matches (and, with ``refine``, sub-pixel refined ones) a frame pair must
keep to be used; a pair with fewer is left out of the fit."""
ORB_KEYPOINTS = 800
CROSS_PATCH = 13
"""Side, pixels, of the patches the blur-invariant stage compares."""
CROSS_MATCHES = 50
"""Matches per frame pair the blur-invariant stage uses (spread over the pair's matches)."""
CROSS_SCALE = 0.03
"""Intensity difference beyond which its robust loss grows linearly."""
PATCH = 24
"""Side, pixels, of the patches that refine each match to sub-pixel accuracy."""
RANSAC_THRESHOLD_PX = 3.0
"""RANSAC inlier distance: loose, since a rolling shutter bends the single homography."""
ROW_KNOTS = 9
"""Rows at which each frame's mean orientation is computed (interpolated between them)."""
EXPOSURE_SAMPLES = 9
"""Orientations averaged over each exposure."""
CENTROID_ITERATIONS = 2
"""Fixed-point steps from a blur centroid back to its scene direction."""
SCAN_STEP = 0.002
"""Step of the coarse time-offset scan, seconds."""
READOUT_ALLOWANCE = 0.05
"""Readout, seconds, up to which a frame's rows must lie inside the log for the frame to be used
(a phone's is 10-35 ms; a fit that goes beyond the log's cover raises)."""
READOUT_STARTS = (0.015, 0.035)
"""Readouts, seconds above the input's, the frame fit is also started from (the best is kept)."""
SOFT_L1_SCALE_PX = 1.0
"""Residual, pixels, beyond which the robust loss grows linearly (frames)."""
IMPROVEMENT = 1e-3
"""A fit must lower the robust cost by this fraction to replace the input values (a refit of a
fitted camera moves by round-off and noise only)."""
POSE_WINDOW = (0.2, 0.5)
"""Durations, seconds, of the pose windows compared with the gyro (as the oracle script)."""
SOFT_L1_SCALE_RAD = math.radians(0.5)
"""The same for pose residuals, radians."""


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` found.

    Attributes:
        camera: the fitted :class:`~torchdeblur.camera.Camera` (the input one, unchanged, when the
            fit did not lower the residual: see ``improved``).
        initial: the camera the fit started from.
        fitted: the names of the fitted parameters.
        values: fitted value per name (``cam_R_imu``: its ``(3, 3)`` matrix).
        uncertainty: 1-sigma per name, from the Jacobian of the robust least squares at the
            solution (``cam_R_imu``: ``(3,)`` radians, per axis of the correction).
        residual_px: ``(before, after)`` rms prediction error, pixels (poses: rotation error
            times the focal length).
        pairs: one dict per frame pair: ``i, j, matches, measured_px, predicted_before_px,
            predicted_after_px`` (median motion of the matches), ``residual_before_px,
            residual_after_px`` (rms), ``skipped`` (``None``, or why the pair was left out of the
            fit: then ``matches`` is the count it fell short with and the motions are NaN). With
            poses, one per window length ``j`` (in poses, ``i = 0``), ``matches`` = the number of
            windows, motions = rotation angle times the focal length, ``skipped`` = ``None``.
        scan: ``(offsets, residual_px)`` of the coarse time-offset scan, seconds and pixels.
        improved: whether the fit lowered the residual; if not, ``camera`` is ``initial``.
        source: ``"frames"`` or ``"poses"``.
    """

    camera: Camera
    initial: Camera
    fitted: Tuple[str, ...]
    values: Dict[str, object]
    uncertainty: Dict[str, object]
    residual_px: Tuple[float, float]
    pairs: List[dict]
    scan: Tuple[np.ndarray, np.ndarray]
    improved: bool
    source: str
    meta: dict = field(default_factory=dict)

    def summary(self) -> str:
        """Before/after residual and each fitted value with its uncertainty, one per line."""
        lines = [f"residual: {self.residual_px[0]:.3f} px -> {self.residual_px[1]:.3f} px"
                 + ("" if self.improved else " (not lowered: the input values are kept)")]
        for name in self.fitted:
            v, s = self.values[name], self.uncertainty[name]
            if name in ("time_offset", "readout_time"):
                lines.append(f"{name}: {v * 1e3:.3f} +- {s * 1e3:.3f} ms")
            elif name == "gyro_scale":
                lines.append(f"{name}: {v:.4f} +- {s:.4f}")
            else:
                angle = math.degrees(float(rotation_angle(np.asarray(v) @ self.initial.cam_R_imu.T)))
                lines.append(f"{name}: {np.round(np.asarray(v), 4).tolist()} ({angle:.3f} deg from the input; "
                             f"+- {np.round(np.degrees(np.asarray(s)), 3).tolist()} deg per axis)")
        return "\n".join(lines)

    def table(self) -> str:
        """The per-pair table, markdown."""
        head = "| i | j | matches | measured px | predicted before px | predicted after px | residual before px | residual after px |"
        rows = [head, "|" + "---|" * 8]
        for p in self.pairs:
            if p.get("skipped"):
                rows.append(f"| {p['i']} | {p['j']} | {p['matches']} | skipped: {p['skipped']} | - | - | - | - |")
                continue
            rows.append(f"| {p['i']} | {p['j']} | {p['matches']} | {p['measured_px']:.2f} | {p['predicted_before_px']:.2f} | "
                        f"{p['predicted_after_px']:.2f} | {p['residual_before_px']:.3f} | {p['residual_after_px']:.3f} |")
        return "\n".join(rows)

    def plot(self, path) -> Path:
        """Draw the residual against the time offset, and predicted vs measured motion per pair.

        Returns:
            the written path (format from its suffix).
        """
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
        offsets, res = self.scan
        a.plot(offsets * 1e3, res, ".-", ms=3)
        a.axvline(self.initial.time_offset * 1e3, color="grey", ls="--", label="input")
        a.axvline(self.camera.time_offset * 1e3, color="k", label="fitted")
        a.set_xlabel("time offset, ms")
        a.set_ylabel("rms residual, px (other values at their input)")
        a.legend()
        idx = np.arange(len(self.pairs))
        b.plot(idx, [p["measured_px"] for p in self.pairs], "ko", label="measured")
        b.plot(idx, [p["predicted_before_px"] for p in self.pairs], "x", label="predicted, input camera")
        b.plot(idx, [p["predicted_after_px"] for p in self.pairs], "+", ms=10, label="predicted, fitted camera")
        b.set_xticks(idx, [f"{p['i']}-{p['j']}" for p in self.pairs], rotation=90 if len(idx) > 12 else 0)
        b.set_xlabel("pair")
        b.set_ylabel("median motion, px")
        b.legend()
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path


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


def _match_covariance(fun, x: np.ndarray, r: np.ndarray, f_scale: float, lower: np.ndarray) -> np.ndarray:
    """``s^2 (J^T J)^-1`` of the soft-L1 fit of the residuals ``fun`` at ``x`` (``r = fun(x)``).

    ``J`` by central differences (forward ones within a step of a ``lower`` bound, such as a
    readout of 0), each row weighted by ``sqrt(rho'(z))``, ``z = (r / f_scale)^2`` (the
    Gauss-Newton part of the robust Hessian, as ``least_squares`` forms it).
    """
    h = 1e-3
    cols = []
    for k in range(len(x)):
        dx = np.zeros_like(x)
        dx[k] = h
        if x[k] - h < lower[k]:
            cols.append((fun(x + dx) - r) / h)
        else:
            cols.append((fun(x + dx) - fun(x - dx)) / (2 * h))
    weight = (1.0 + (r / f_scale) ** 2) ** -0.25
    j = np.stack(cols, axis=1) * weight[:, None]
    s2 = _soft_l1(r, f_scale) / max(r.size - len(x), 1)
    return s2 * np.linalg.pinv(j.T @ j)


def _covariance(res, dof: int) -> np.ndarray:
    """Gauss-Newton covariance ``s^2 (J^T J)^-1`` of a robust fit (``res.jac`` carries the loss)."""
    j = res.jac
    s2 = 2.0 * res.cost / max(dof, 1)
    return s2 * np.linalg.pinv(j.T @ j)


# ----------------------------------------------------------------------------------------------
# frames
# ----------------------------------------------------------------------------------------------


def _grey_frames(frames, camera: Camera) -> np.ndarray:
    """``(N, H, W)`` float64 luminance in [0, 1] from a tensor/array or a list of image paths."""
    if isinstance(frames, (list, tuple)) and frames and isinstance(frames[0], (str, Path)):
        from ..photo.io import read_image

        images = [read_image(p)[0] for p in frames]
        sizes = sorted({tuple(x.shape) for x in images})
        if len(sizes) > 1:
            raise ShapeError(f"`frames` must all have one size and channel count, got {sizes}")
        frames = torch.stack(images)
    if isinstance(frames, np.ndarray):
        frames = torch.from_numpy(frames)
    if not isinstance(frames, torch.Tensor):
        raise InputTypeError(f"`frames` must be an (N, C, H, W) tensor or a list of image paths, got {type(frames).__name__}")
    if frames.ndim != 4:
        raise ShapeError(f"`frames` must have shape (N, C, H, W), got {tuple(frames.shape)}")
    if frames.shape[0] < 2:
        raise CalibrationError(f"`frames` must hold at least two frames (motion is measured between frames), got {frames.shape[0]}")
    if not frames.is_floating_point():
        raise InputTypeError(f"`frames` must be floating point in [0, 1], got dtype {frames.dtype}")
    x = frames.detach().cpu().to(torch.float64).numpy()
    if not np.isfinite(x).all() or x.min() < 0 or x.max() > 1:
        raise InputValueError(f"`frames` must be finite values in [0, 1], got range [{np.nanmin(x):.3g}, {np.nanmax(x):.3g}]")
    if tuple(x.shape[-2:]) != camera.image_size:
        raise ShapeError(
            f"`frames` are {tuple(x.shape[-2:])} (H, W) but the camera is for {camera.image_size}: build it with "
            "Camera.from_profile(..., image_size=(H, W))"
        )
    if x.shape[1] == 3:
        return x[:, 0] * 0.2125 + x[:, 1] * 0.7154 + x[:, 2] * 0.0721
    return x.mean(axis=1)


def _features(grey: np.ndarray, feature_scale: float):
    from skimage.feature import ORB
    from skimage.transform import rescale

    img = grey if feature_scale == 1.0 else rescale(grey, feature_scale, anti_aliasing=True)
    orb = ORB(n_keypoints=ORB_KEYPOINTS, fast_threshold=0.05)
    try:
        orb.detect_and_extract(img)
    except RuntimeError:  # no keypoints at all (a flat frame)
        return np.zeros((0, 2)), np.zeros((0, 256), dtype=bool)
    return orb.keypoints[:, ::-1] / feature_scale, orb.descriptors  # (u, v) in full-resolution pixels


def _match(fa, fb, i: int, j: int) -> Tuple[np.ndarray, np.ndarray, Optional[str]]:
    """RANSAC-inlier matches ``(src (n, 2), dst (n, 2), None)`` between frames ``i`` and ``j``.

    With fewer than :data:`MIN_MATCHES`: ``(src, dst, counts)``, the consistent matches found
    (possibly none) and what was counted (``"11 matched, 0 consistent with one homography"``).
    """
    from skimage.feature import match_descriptors
    from skimage.measure import ransac
    from skimage.transform import ProjectiveTransform

    (ka, da), (kb, db) = fa, fb
    m = match_descriptors(da, db, cross_check=True, max_ratio=0.8) if len(ka) and len(kb) else np.zeros((0, 2), int)
    empty = np.zeros((0, 2))
    if len(m) >= MIN_MATCHES:
        src, dst = ka[m[:, 0]], kb[m[:, 1]]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ransac's own warning on degenerate samples: judged by the count
            _, inliers = ransac((src, dst), ProjectiveTransform, min_samples=4, residual_threshold=RANSAC_THRESHOLD_PX,
                                max_trials=1000, rng=0)
        if inliers is not None:
            src, dst = src[inliers], dst[inliers]
            if len(src) >= MIN_MATCHES:
                return src, dst, None
            return src, dst, f"{len(m)} matched, {len(src)} consistent with one homography"
    return empty, empty, f"{len(m)} matched, 0 consistent with one homography"


def _too_few(i: int, j: int, counts: str, refined: bool) -> str:
    """Why the pair of frames ``i`` and ``j`` cannot be used: ``counts`` from :func:`_match` or the refinement."""
    why = ("features near the border or without texture are dropped" if refined
           else "the frames show too little texture, too much blur, or different scenes")
    return f"frames {i} and {j} share too few feature matches: {counts} (need MIN_MATCHES = {MIN_MATCHES}): {why}"


def _refine(a: np.ndarray, b: np.ndarray, src: np.ndarray, dst: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Sub-pixel matches: ``dst`` moved to where the patch of ``a`` at ``src`` lies in ``b``.

    ORB keypoints sit on whole pixels (of their pyramid level); a windowed cross-correlation
    (not phase correlation: whitening weights the blur's phase and biased the gyro scale by 3 %)
    of ``PATCH`` x ``PATCH`` patches, upsampled 20x, measures each match's displacement, the
    shift that aligns the two blurred patches (rms error at the true camera, 7 frames of 360 x 480
    blurred over 20 ms: 1.2 px from ORB alone, 0.7 px refined). Matches whose patch leaves either
    frame, or whose correction exceeds a pixel and a half (another feature), are dropped.
    """
    from skimage.registration import phase_cross_correlation

    r = PATCH // 2
    h, w = a.shape
    win = np.outer(np.hanning(PATCH), np.hanning(PATCH))
    s0, d0 = np.round(src).astype(int), np.round(dst).astype(int)
    ok = ((s0 >= r) & (s0 < [w - r, h - r]) & (d0 >= r) & (d0 < [w - r, h - r])).all(axis=1)
    out_s, out_d = [], []
    for (us, vs), (ud, vd) in zip(s0[ok], d0[ok]):
        pa = a[vs - r:vs + r, us - r:us + r]
        pb = b[vd - r:vd + r, ud - r:ud + r]
        if pa.std() < 1e-3 or pb.std() < 1e-3:
            continue
        shift, _, _ = phase_cross_correlation((pa - pa.mean()) * win, (pb - pb.mean()) * win, upsample_factor=20, normalization=None)
        if np.abs(shift).max() > 1.5:
            continue
        out_s.append((us, vs))
        out_d.append((ud - shift[1], vd - shift[0]))
    return np.array(out_s, dtype=np.float64).reshape(-1, 2), np.array(out_d, dtype=np.float64).reshape(-1, 2)


class _FrameModel:
    """Predicted positions of the matches for a camera: ``H_ij = K R_j^T R_i K^-1`` per row."""

    def __init__(self, log, camera: Camera, frame_times: np.ndarray, exposure_time: float, pairs):
        self.log, self.frame_times, self.exposure, self.pairs = log, frame_times, exposure_time, pairs
        h = camera.image_size[0]
        self.h = h
        self.knots = np.linspace(0.0, h - 1.0, ROW_KNOTS)
        self.offsets = np.linspace(0.0, exposure_time, EXPOSURE_SAMPLES)
        w = np.full(EXPOSURE_SAMPLES, 1.0 / (EXPOSURE_SAMPLES - 1))
        w[[0, -1]] *= 0.5
        self.weights = w

    def span(self, camera: Camera) -> Tuple[float, float]:
        t = self.frame_times + camera.time_offset
        return float(t.min()), float(t.max() + self.exposure + camera.readout_time)

    def covered(self, camera: Camera) -> bool:
        a, b = self.span(camera)
        try:
            self.log.require_span(a, b, name="frames")
        except ExposureError:
            return False
        return True

    def homographies(self, camera: Camera) -> np.ndarray:
        """``(N, ROW_KNOTS, EXPOSURE_SAMPLES, 3, 3)``: ``K R(t_s)^T K^-1`` over each frame's exposure at each knot row."""
        delays = camera.row_delay(self.knots)
        t = (self.frame_times[:, None, None] + camera.time_offset + delays[None, :, None] + self.offsets[None, None, :])
        flat = t.ravel()
        order = np.argsort(flat, kind="stable")
        a, b = self.span(camera)
        motion = Motion(self.log, camera, (a, b))
        rot = np.empty((flat.size, 3, 3))
        rot[order] = motion.trajectory(np.r_[a, flat[order]]).rotations[1:]
        k = camera.K
        return k @ np.swapaxes(rot, -1, -2).reshape(t.shape + (3, 3)) @ np.linalg.inv(k)

    def _at_rows(self, m: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(n, ...)``: the knots' values ``m`` ``(ROW_KNOTS, ...)`` interpolated linearly to rows ``v``."""
        a = np.clip(v, 0, self.h - 1) / max(self.h - 1, 1) * (ROW_KNOTS - 1)
        b0 = np.clip(np.floor(a).astype(int), 0, ROW_KNOTS - 2)
        f = (a - b0).reshape((-1,) + (1,) * (m.ndim - 1))
        return (1 - f) * m[b0] + f * m[b0 + 1]

    def _centroid(self, hs: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``(n, 2)``: the time-weighted mean of ``proj(H_s x)`` over ``hs`` ``(n, S, 3, 3)``, ``x`` ``(n, 3)``."""
        q = np.einsum("nsij,nj->nsi", hs, x)
        return np.einsum("s,nsi->ni", self.weights, q[..., :2] / q[..., 2:3])

    def predict(self, camera: Camera) -> List[np.ndarray]:
        """Predicted ``dst`` ``(n, 2)`` of every pair's matches: the centroid of each feature's blur in frame ``j``."""
        return [np.einsum("s,nsi->ni", self.weights, pj) for _, pj in self.paths(camera)]

    def paths(self, camera: Camera, pairs=None):
        """Per pair: ``(path_i, path_j)`` ``(n, S, 2)``, where the scene point whose blur centroid
        in frame ``i`` is ``src`` lies over each frame's exposure.

        That point's direction ``x`` is found by :data:`CENTROID_ITERATIONS` fixed-point steps
        from the inverse of the exposure's mean homography.
        """
        hs = self.homographies(camera)
        out = []
        for (i, j, src, dst) in (self.pairs if pairs is None else pairs):
            hi = self._at_rows(hs[i], src[:, 1])
            hj = self._at_rows(hs[j], dst[:, 1])
            mi = np.einsum("s,nsij->nij", self.weights, hi)
            q = src.copy()
            for _ in range(CENTROID_ITERATIONS):
                x = np.linalg.solve(mi, np.c_[q, np.ones(len(q))][..., None])[..., 0]
                q = q + (src - self._centroid(hi, x))
            x = np.linalg.solve(mi, np.c_[q, np.ones(len(q))][..., None])[..., 0]
            pi, pj = (np.einsum("nsij,nj->nsi", h, x) for h in (hi, hj))
            out.append((pi[..., :2] / pi[..., 2:3], pj[..., :2] / pj[..., 2:3]))
        return out

    def residuals(self, camera: Camera) -> np.ndarray:
        return np.concatenate([(p - d).ravel() for p, (_, _, _, d) in zip(self.predict(camera), self.pairs)])


class _CrossBlurModel:
    """Blur-invariant photometric residuals: frame ``i`` blurred by frame ``j``'s PSF against frame
    ``j`` blurred by frame ``i``'s, on a patch around each match.

    Locally each blurred frame is the scene convolved with its PSF, ``B_i = S * k_i``, so
    ``B_i * k_j = B_j * k_i`` whatever the scene, and the PSFs and the relative position both come
    from the camera being fitted. Feature positions in blurred frames are biased by the blur's
    shape (a cross-correlation peak is not a centroid); this comparison is not.
    """

    def __init__(self, frames: np.ndarray, geometric: _FrameModel):
        self.frames, self.model = frames, geometric
        r = CROSS_PATCH // 2
        o = np.arange(-r, r + 1, dtype=np.float64)
        self.grid = np.stack(np.meshgrid(o, o, indexing="xy"), axis=-1).reshape(-1, 2)  # (P, 2) as (du, dv)
        self.pairs = []
        for (i, j, src, dst) in geometric.pairs:
            keep = np.unique(np.linspace(0, len(src) - 1, min(len(src), CROSS_MATCHES)).round().astype(int))
            self.pairs.append((i, j, src[keep], dst[keep]))

    def _sample(self, image: np.ndarray, uv: np.ndarray) -> np.ndarray:
        from scipy.ndimage import map_coordinates

        flat = uv.reshape(-1, 2)
        return map_coordinates(image, [flat[:, 1], flat[:, 0]], order=1, mode="nearest").reshape(uv.shape[:-1])

    def residuals(self, camera: Camera) -> np.ndarray:
        w = self.model.weights
        out = []
        for (i, j, src, _), (pi, pj) in zip(self.pairs, self.model.paths(camera, self.pairs)):
            ci, cj = np.einsum("s,nsi->ni", w, pi), np.einsum("s,nsi->ni", w, pj)  # the centroids (ci = src)
            # B_i * k_j around ci and B_j * k_i around cj, on the same patch grid
            at_i = ci[:, None, None, :] + self.grid[None, None] + (cj[:, None, :] - pj)[:, :, None, :]
            at_j = cj[:, None, None, :] + self.grid[None, None] + (ci[:, None, :] - pi)[:, :, None, :]
            a = np.einsum("s,nsp->np", w, self._sample(self.frames[i], at_i))
            b = np.einsum("s,nsp->np", w, self._sample(self.frames[j], at_j))
            out.append((a - b).ravel())
        return np.concatenate(out)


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


def _covered_frames(log, camera: Camera, t: np.ndarray, exposure_time: float, search: float) -> np.ndarray:
    """The indices of the frames whose exposure the log covers at every time offset the fit tries.

    A frame is kept where ``[t + offset - search, t + offset + search + exposure_time +
    readout]`` lies inside the log without a gap, with the readout up to
    :data:`READOUT_ALLOWANCE`; the others are left out with a warning naming them.

    Raises:
        ExposureError: fewer than two frames are covered (each frame's window and the log's span
            are named).
    """
    readout = max(camera.readout_time, READOUT_ALLOWANCE)
    windows = [(ti + camera.time_offset - search, ti + camera.time_offset + search + exposure_time + readout) for ti in t]
    reasons = {}
    for k, (a, b) in enumerate(windows):
        try:
            log.require_span(a, b, name=f"frame {k}")
        except ExposureError as exc:
            reasons[k] = str(exc)
    kept = np.array([k for k in range(len(t)) if k not in reasons], dtype=int)
    span = f"[{format_time(log.time[0])}, {format_time(log.time[-1])}] s"
    if len(kept) < 2:
        raise ExposureError(
            f"{len(t) - len(kept)} of the {len(t)} frames lie outside the log (the IMU log spans {span}) at some time offset "
            f"within +-{search:g} s of {camera.time_offset:g} s (readout up to {readout * 1e3:.3g} ms); at least two must lie "
            "inside: "
            + "; ".join(reasons.values()) + ". Check both clocks (frame_times and the log's are read as written)")
    if reasons:
        warnings.warn(
            f"frame(s) {', '.join(map(str, reasons))} of {len(t)} are left out of the calibration: their exposures "
            f"(+-{search:g} s of time-offset search, readout up to {readout * 1e3:.3g} ms) reach outside the IMU log {span} "
            f"(first: {next(iter(reasons.values()))})", TorchDeblurWarning, stacklevel=4)
    return kept


def _fit_frames(log, camera, frames, frame_times, exposure_time, fit, search, feature_scale, refine, cross_blur) -> Calibration:
    grey = _grey_frames(frames, camera)
    n = len(grey)
    if frame_times is None:
        raise InputValueError("`frame_times` must be given with `frames`: the exposure start of each frame's first row")
    if exposure_time is None:
        raise InputValueError("`exposure_time` must be given with `frames`, seconds")
    t = as_float64_array(frame_times, "frame_times", ndim=1)
    if t.shape != (n,):
        raise ShapeError(f"`frame_times` must have shape (N,) = ({n},), one per frame, got {t.shape}")
    check_increasing(t, "frame_times")
    exposure_time = check_positive(exposure_time, "exposure_time", strict=False)
    index = _covered_frames(log, camera, t, exposure_time, search)
    grey, t = grey[index], t[index]
    n = len(grey)
    feats = [_features(g, feature_scale) for g in grey]
    pairs, skipped = [], []  # skipped: (i, j, matches kept, counts, reason)
    for i in range(n - 1):
        src, dst, counts = _match(feats[i], feats[i + 1], i, i + 1)
        refined = False
        if counts is None and refine:
            kept = len(src)
            src, dst = _refine(grey[i], grey[i + 1], src, dst)
            if len(src) < MIN_MATCHES:
                counts, refined = f"{kept} consistent with one homography, {len(src)} left after the sub-pixel refinement", True
        if counts is None:
            pairs.append((i, i + 1, src, dst))
        else:
            skipped.append((i, i + 1, len(src), counts, _too_few(index[i], index[i + 1], counts, refined)))
    if not pairs:
        reasons = "; ".join(reason for (*_, reason) in skipped)
        raise CalibrationError(reasons if n == 2 else f"none of the {n - 1} frame pairs can be used: {reasons}")
    for (*_, reason) in skipped:  # the other pairs fit: leave these out, and say so
        warnings.warn(f"{reason}; the pair is left out of the fit ({len(pairs)} of {n - 1} pairs used)",
                      TorchDeblurWarning, stacklevel=3)
    model = _FrameModel(log, camera, t, exposure_time, pairs)
    params = _Params(camera, fit)
    x_init = params.x0()
    measured = np.concatenate([(d - s).ravel() for (_, _, s, d) in pairs])

    def fun(x):
        return model.residuals(params.camera_at(x))

    r_init = fun(x_init)
    # coarse scan of the time offset, other values at their input
    offsets = camera.time_offset + np.arange(-search, search + SCAN_STEP / 2, SCAN_STEP)
    scan, costs = np.full(len(offsets), np.nan), np.full(len(offsets), np.inf)
    for k, off in enumerate(offsets):
        cam_k = replace(camera, time_offset=float(off))
        if model.covered(cam_k):
            r = model.residuals(cam_k)
            scan[k], costs[k] = _point_rms(r), _soft_l1(r, SOFT_L1_SCALE_PX)
    x_start = x_init.copy()
    if "time_offset" in fit and np.isfinite(costs).any():
        x_start = params.with_first_row_offset(x_start, float(offsets[int(np.argmin(costs))]))
    motion_note = (f"the matched features move by {np.median(np.linalg.norm(measured.reshape(-1, 2), axis=1)):.3g} px "
                   f"(median) between frames")
    _check_determined(fun, params, x_start, "frames", motion_note)
    starts = [x_start]
    if "readout_time" in fit:  # the readout's basin is narrow when started far from it: start at a few
        k = fit.index("readout_time")
        for extra in READOUT_STARTS:
            x = x_start.copy()
            x[k] += extra / UNIT["readout_time"]
            starts.append(x)
    res = min((_solve(fun, params, x, SOFT_L1_SCALE_PX) for x in starts), key=lambda r: r.cost)
    if cross_blur:
        cross = _CrossBlurModel(grey, model)
        res = _solve(lambda x: cross.residuals(params.camera_at(x)), params, res.x, CROSS_SCALE)
    before = _point_rms(r_init)
    after_r = fun(res.x)
    improved = _soft_l1(after_r, SOFT_L1_SCALE_PX) < (1 - IMPROVEMENT) * _soft_l1(r_init, SOFT_L1_SCALE_PX)
    fitted_cam = params.camera_at(res.x)
    # the uncertainty from the matches (about independent), also after the photometric stage: the
    # pixels of a patch are not, and their Jacobian claimed ten times less than the errors seen
    cov = _match_covariance(fun, res.x, after_r, SOFT_L1_SCALE_PX, params.bounds()[0])
    pred0, pred1 = model.predict(camera), model.predict(fitted_cam)
    table = []
    for (i, j, s, d), p0, p1 in zip(pairs, pred0, pred1):
        table.append({
            "i": int(index[i]), "j": int(index[j]), "matches": len(s),
            "measured_px": float(np.median(np.linalg.norm(d - s, axis=1))),
            "predicted_before_px": float(np.median(np.linalg.norm(p0 - s, axis=1))),
            "predicted_after_px": float(np.median(np.linalg.norm(p1 - s, axis=1))),
            "residual_before_px": _point_rms(p0 - d),
            "residual_after_px": _point_rms(p1 - d),
            "skipped": None,
        })
    nan = float("nan")
    for (i, j, count, counts, _) in skipped:
        table.append({"i": int(index[i]), "j": int(index[j]), "matches": count, "measured_px": nan, "predicted_before_px": nan,
                      "predicted_after_px": nan, "residual_before_px": nan, "residual_after_px": nan, "skipped": counts})
    table.sort(key=lambda p: p["i"])
    return _result(camera, fitted_cam, params, res, cov, before, _point_rms(after_r), improved, table,
                   (offsets, scan), "frames", {"matches": int(sum(len(s) for (_, _, s, _) in pairs)),
                                                "skipped_pairs": [(int(index[i]), int(index[j])) for (i, j, *_) in skipped],
                                                "frames_used": [int(k) for k in index]})


def _solve(fun, params: _Params, x_start: np.ndarray, f_scale: float):
    lo, hi = params.bounds()
    x_start = np.clip(x_start, lo, hi)
    try:
        return least_squares(fun, x_start, loss="soft_l1", f_scale=f_scale, bounds=(lo, hi), x_scale=1.0,
                             diff_step=1e-4, max_nfev=200, ftol=1e-6, xtol=1e-6)
    except ExposureError as exc:
        raise CalibrationError(
            f"the fit moved the frames outside the log ({exc}); the log must cover the frames plus the time-offset search"
        ) from None


def _result(camera, fitted_cam, params, res, cov, before, after, improved, table, scan, source, meta) -> Calibration:
    values = {name: (np.asarray(fitted_cam.cam_R_imu) if name == "cam_R_imu" else getattr(fitted_cam, name))
              for name in params.fit}
    sigmas = params.sigmas(cov)
    if not improved:
        warnings.warn(
            f"the calibration did not lower the residual ({before:.3f} px -> {after:.3f} px rms, robust cost not lower): "
            "the input camera's values are kept",
            TorchDeblurWarning,
            stacklevel=3,
        )
    return Calibration(
        camera=fitted_cam if improved else camera, initial=camera, fitted=params.fit, values=values, uncertainty=sigmas,
        residual_px=(before, after if improved else before), pairs=table, scan=scan, improved=improved, source=source,
        meta=dict(meta, nfev=int(res.nfev), status=int(res.status)),
    )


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
            f"`pose_times` with time_offset {camera.time_offset:.6g} s lie at [{t[0] + camera.time_offset:.6g}, "
            f"{t[-1] + camera.time_offset:.6g}] s, not enough of them inside the log [{log.time[0]:.6g}, {log.time[-1]:.6g}] s"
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


def calibrate(
    log,
    camera: Camera,
    *,
    frames=None,
    frame_times=None,
    exposure_time: Optional[float] = None,
    poses=None,
    pose_times=None,
    fit: Optional[Sequence[str]] = None,
    search: float = 0.1,
    feature_scale: float = 1.0,
    refine: bool = True,
    cross_blur: bool = True,
) -> Calibration:
    """Fit the camera's time offset, readout and gyro scale to what the photos show.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog` covering the frames (plus ``search`` either side).
        camera: the camera to start from (its values are the nominal ones); ``image_size`` = the
            frames'.
        frames: ``(N, C, H, W)`` values in [0, 1] (tensor or array), or a list of image paths;
            ``N >= 2``. Consecutive frames are matched.
        frame_times: ``(N,)`` exposure start of each frame's first row, camera clock, seconds.
        exposure_time: seconds, the same for every frame.
        poses: ``(M, 3, 3)`` camera orientations ``world_R_cam`` from another source (e.g.
            structure-from-motion), instead of frames.
        pose_times: ``(M,)`` their times, camera clock, seconds.
        fit: names among :data:`PARAMETERS`; ``None`` = :data:`FRAME_FIT` for frames,
            :data:`POSE_FIT` for poses. ``"cam_R_imu"`` is a small rotation correction with
            frames, and the whole IMU-to-camera rotation (Kabsch, then refined) with poses.
        search: half-width, seconds, of the coarse time-offset scan around ``camera.time_offset``.
        feature_scale: frames are resampled by this factor for feature detection (``0.5`` is
            faster at a similar number of matches on 360 x 480 bursts).
        refine: refine each match by patch cross-correlation at full resolution.
        cross_blur: after the fit to the matches, refine it on blur-invariant photometric
            residuals (:class:`_CrossBlurModel`); the uncertainties still come from the matches' robust
            Jacobian at the final values (the photometric residuals are correlated within a patch).

    Returns:
        :class:`Calibration`; ``.camera`` is the fitted camera.

    Raises:
        CalibrationError: fewer than two frames or poses; no frame pair with enough matches
            (:data:`MIN_MATCHES`; the message names each pair and its counts); a fitted parameter
            that the observations cannot determine (no rotation in the burst, or too few usable
            pairs; the message names it); ``readout_time`` asked of poses.
        ExposureError: the frames (or poses) lie outside the log on its clock.
        InputValueError, ShapeError, InputTypeError: malformed arguments (named).

    Warns:
        TorchDeblurWarning: the fit did not lower the residual; the input values are kept. A frame
            pair with too few matches (named, with its counts) is left out of the fit, while
            another pair remains.
    """
    if (frames is None) == (poses is None):
        raise InputValueError("pass either `frames` (with frame_times, exposure_time) or `poses` (with pose_times), not "
                              + ("both" if frames is not None else "neither"))
    if not isinstance(camera, Camera):
        raise InputTypeError(f"`camera` must be a Camera, got {type(camera).__name__}")
    search = check_positive(search, "search")
    if frames is not None:
        fit = _check_fit(fit, FRAME_FIT, "frames")
        feature_scale = check_positive(feature_scale, "feature_scale")
        return _fit_frames(log, camera, frames, frame_times, exposure_time, fit, search, feature_scale, refine, cross_blur)
    fit = _check_fit(fit, POSE_FIT, "poses")
    return _fit_poses(log, camera, poses, pose_times, fit, search)


__all__ = ["Calibration", "calibrate", "exif_frame_times", "PARAMETERS", "FRAME_FIT", "POSE_FIT"]
