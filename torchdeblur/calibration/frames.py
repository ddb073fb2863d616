"""Calibration from the frames of a burst: matches between consecutive frames, predicted by the gyro.

A burst or video frames, blurred as the normal case: ORB feature matches between consecutive
frames (scikit-image), filtered by a RANSAC homography and refined to sub-pixel accuracy by
patch cross-correlation; each match is predicted through ``H_ij = K R_j^T R_i K^-1`` per row
(rolling shutter), at the centroid of the feature's blur over each exposure. Then a
blur-invariant stage refines the fit: around each match, frame ``i`` blurred with frame ``j``'s
predicted PSF against frame ``j`` blurred with frame ``i``'s. The position of a feature in a
blurred frame is biased by the blur's shape: on 20 synthetic bursts with exposures up to 30 ms,
9 met the targets (1 ms, 1 ms, 1 %) without this stage (scale errors up to 2.8 %) and 19 with
it, case 2 refused then for one pair with too few matches. Such a pair (fewer than
:data:`MIN_MATCHES`) is left out of the fit, with a warning and ``skipped`` in its row of
:attr:`~torchdeblur.calibration.result.Calibration.pairs`, and the fit needs one usable pair:
20 of 20 met the targets, case 2 from 4 of its 5 pairs (``scripts/results/calibration_study.md``).

References:
    Karpenko, Jacobs, Baek, Levoy, "Digital video stabilization and rolling shutter correction
    using gyroscopes", Stanford CSTR 2011-03 (time offset and readout from feature tracks).
    Rublee, Rabaud, Konolige, Bradski, "ORB: an efficient alternative to SIFT or SURF", ICCV 2011.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np
import torch

from .._check import as_float64_array, check_increasing, check_positive, format_time
from ..motion.camera import Camera
from ..errors import CalibrationError, ExposureError, InputTypeError, InputValueError, ShapeError, TorchDeblurWarning
from ..motion.motion import Motion, Trajectory, homography_matrices
from .fit import (IMPROVEMENT, SCAN_STEP, UNIT, _check_determined, _match_covariance, _Params, _point_rms, _soft_l1,
                  _solve)
from .result import Calibration, _result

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






READOUT_ALLOWANCE = 0.05
"""Readout, seconds, up to which a frame's rows must lie inside the log for the frame to be used
(a phone's is 10-35 ms; a fit that goes beyond the log's cover raises)."""



READOUT_STARTS = (0.015, 0.035)
"""Readouts, seconds above the input's, the frame fit is also started from (the best is kept)."""



SOFT_L1_SCALE_PX = 1.0
"""Residual, pixels, beyond which the robust loss grows linearly (frames)."""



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
        return homography_matrices(camera.K, Trajectory(flat, rot), None).reshape(t.shape + (3, 3))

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

    def residuals(self, camera: Camera, predicted: Optional[List[np.ndarray]] = None) -> np.ndarray:
        """``(2 n,)`` predicted minus matched ``dst`` of every pair (``predicted``: :meth:`predict`'s, if made)."""
        predicted = self.predict(camera) if predicted is None else predicted
        return np.concatenate([(p - d).ravel() for p, (_, _, _, d) in zip(predicted, self.pairs)])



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

    pred0 = model.predict(camera)
    r_init = model.residuals(camera, pred0)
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
    fitted_cam = params.camera_at(res.x)
    pred1 = model.predict(fitted_cam)
    after_r = model.residuals(fitted_cam, pred1)
    improved = _soft_l1(after_r, SOFT_L1_SCALE_PX) < (1 - IMPROVEMENT) * _soft_l1(r_init, SOFT_L1_SCALE_PX)
    # the uncertainty from the matches (about independent), also after the photometric stage: the
    # pixels of a patch are not, and their Jacobian claimed ten times less than the errors seen
    cov = _match_covariance(fun, res.x, after_r, SOFT_L1_SCALE_PX, params.bounds()[0])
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


__all__ = ["CENTROID_ITERATIONS", "CROSS_MATCHES", "CROSS_PATCH", "CROSS_SCALE", "EXPOSURE_SAMPLES", "MIN_MATCHES",
           "ORB_KEYPOINTS", "PATCH", "RANSAC_THRESHOLD_PX", "READOUT_ALLOWANCE", "READOUT_STARTS", "ROW_KNOTS",
           "SOFT_L1_SCALE_PX"]
