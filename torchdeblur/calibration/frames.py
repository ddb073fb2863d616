"""Calibration from the frames of a burst or a video: gyro-guided matches, a parallax-free fit.

Blurred frames are the normal case (a phone shaken by hand blurs 100-250 px in 10-20 ms), and
feature detectors find almost nothing in them; so the gyro guides the matching
(:mod:`~torchdeblur.calibration.matching`) and the fit refines the gyro's calibration:

0. a scan of the time offset by how well each hypothesis predicts the frames
   (:func:`~torchdeblur.calibration.matching.alignment_score`, no matching), ``+-search``;
1. pass 1: cross-blurred patch correlation on a grid at the coarsest level, in windows of
   :data:`PASS_WINDOW` ``[0]`` around the prediction; a fit (below);
2. per pair, a smooth correction of the prediction from pass 1's inliers (an affine field and a
   parallax gain, :func:`~torchdeblur.calibration.matching.pair_correction`);
3. pass 2 at twice the resolution, refined at twice that again, in windows of
   :data:`PASS_WINDOW` ``[1]`` (:data:`UNCORRECTED_WINDOW` for a pair without a correction);
4. the fit again. Each fit: the inliers at its start (median + 4 MAD of the residuals, floor
   3 px, :func:`~torchdeblur.calibration.fit._inliers`), soft-L1 least squares
   (:data:`SOFT_L1_SCALE_PX`) on at most :data:`FIT_MATCHES` of them per pair, the inliers at
   that fit, and the same fit again on those.

The residual: a hand-held camera also moves, 5-19 cm between the frames of the real iPhone
video, and the parallax (10-20 % of the image motion there, nearly parallel to it) read as
rotation gave gyro_scale 1.16 where the gyro is right within about 1 %. ``residual="epipolar"``
is parallax-free (:class:`~torchdeblur.calibration.model._Epipolar`: each match's distance to its
pair's epipolar plane, the translation direction solved per pair); ``"rotation"`` is the
predicted-minus-measured position, exact for a camera that only turns and better conditioned
there (the epipolar fit trades the gyro scale against each pair's translation). ``"auto"``, the
default, fits both and keeps the epipolar one where the rotation-only one leaves parallax
(:data:`PARALLAX_RATIO`). The matching is blur-invariant itself, so the former second stage
(photometric residuals of frame ``i`` blurred with ``j``'s PSF against ``j`` blurred with
``i``'s, at rotation-only positions) is gone: on frames 15-25 of the real video it moved
gyro_scale from 0.991 to 1.119, the parallax again. A pair with fewer than :data:`MIN_MATCHES`
inliers is left out of the fit, with a warning and ``skipped`` in its row of
:attr:`~torchdeblur.calibration.result.Calibration.pairs`. Measured: synthetic 1920 x 1080
bursts in ``scripts/results/calibration_study.md``, the real video in
``scripts/results/real_calibration.md``.

References:
    Karpenko, Jacobs, Baek, Levoy, "Digital video stabilization and rolling shutter correction
    using gyroscopes", Stanford CSTR 2011-03 (time offset and readout from feature tracks).
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch

from .._check import as_float64_array, check_increasing, check_positive, format_time
from ..errors import CalibrationError, ExposureError, InputValueError, ShapeError, TorchDeblurWarning
from ..motion.camera import FRAME_TIMES_AT, Camera, exposure_start
from . import matching as M
from .fit import (IMPROVEMENT, SCAN_STEP, UNIT, _check_determined, _covariance, _inliers, _Params, _point_rms, _soft_l1, _solve,
                  _spread)
from .model import _Epipolar, _FrameModel
from .result import Calibration, _result

MIN_MATCHES = 12
"""Fewest inlier matches a frame pair must keep to be used; a pair with fewer is left out of the fit."""

FIT_MATCHES = 64
FIT_TOTAL = 1536
"""Matches per pair (evenly spread over its grid) the least squares uses, at most
``FIT_MATCHES`` and ``FIT_TOTAL`` over all pairs (a video's 55 pairs: 27 each); the inliers are
judged on all of them."""

PASS_WINDOW = ((0.35, 2.0), (0.08, 2.0))
"""Search half-width of each pass: ``(fraction, pixels)``, the fraction of the pair's predicted
motion (median, full resolution) plus that many pixels of the pass's level."""

UNCORRECTED_WINDOW = (0.25, 3.0)
"""The second pass's window for a pair with too few first-pass inliers for a correction."""

MIN_CORRECTION = 20
"""Fewest first-pass inliers a pair needs for its correction (:func:`~torchdeblur.calibration.matching.pair_correction`)."""

SCAN_PAIRS = 8
"""Frame pairs (evenly spread) the time-offset scan scores."""

SCAN_POINTS = 48
"""Grid points per pair (the most textured) the scan scores."""

SCAN_COARSE_STEP = 0.008
"""Step, seconds, of the scan over ``+-search``; then :data:`~torchdeblur.calibration.fit.SCAN_STEP`
around its best, and a parabola through the best three."""

READOUT_ALLOWANCE = 0.05
"""Readout, seconds, up to which a frame's rows must lie inside the log for the frame to be used
(a phone's is 10-35 ms; a fit that goes beyond the log's cover raises)."""

READOUT_STARTS = (0.015, 0.035)
"""Readouts, seconds above the input's, the first fit is also started from (the best is kept)."""

SOFT_L1_SCALE_PX = 1.0
"""Residual, pixels, beyond which the robust loss grows linearly (frames)."""

RESIDUALS = ("auto", "epipolar", "rotation")
"""The frame fit's residuals: the parallax-free one where the data show parallax (default), the
parallax-free one, or the rotation-only one."""

PARALLAX_RATIO = 5.0
PARALLAX_MIN_PX = 1.0
"""``residual="auto"`` keeps the parallax-free fit where the rotation-only fit's median error
exceeds ``PARALLAX_RATIO`` times the parallax-free fit's and ``PARALLAX_MIN_PX`` pixels, else the
rotation-only fit, which is the better conditioned where the camera only turns (its gyro scale
is not traded against a translation of each pair; on rendered 5-7 frame bursts the parallax-free
fit alone missed the targets in 5 of 10, ``scripts/results/calibration_study.md``). Errors of
equal spread in every direction give a ratio of about 1.75 (a 2-d length against one
component); matching errors along the blur, the long axis of a PSF, raised it to 3.4 on a
rendered burst that only turns; the parallax of the real iPhone video gives 15-20."""


# ----------------------------------------------------------------------------------------------
# input
# ----------------------------------------------------------------------------------------------


def _grey_frames(frames, camera: Camera) -> List[np.ndarray]:
    """``N`` float32 ``(H, W)`` luminances in [0, 1] from an ``(N, C, H, W)`` tensor or array, or a
    list of ``(C, H, W)`` tensors, arrays or image paths (all of one size and channel count;
    :func:`~torchdeblur.photo.io.read_burst`)."""
    from ..photo.io import read_burst

    stack, _ = read_burst(frames)
    if stack.shape[0] < 2:
        raise CalibrationError(f"`frames` must hold at least two frames (motion is measured between frames), got {stack.shape[0]}")
    if tuple(stack.shape[-2:]) != camera.image_size:
        raise ShapeError(
            f"`frames` are {tuple(stack.shape[-2:])} (H, W) but the camera is for {camera.image_size}: build it with "
            "Camera.from_profile(..., image_size=(H, W))"
        )
    a = stack.detach().cpu().to(torch.float32).numpy()
    return [f[0] * 0.2125 + f[1] * 0.7154 + f[2] * 0.0721 if f.shape[0] == 3 else f.mean(axis=0) for f in a]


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


def _too_few(i: int, j: int, counts: str) -> str:
    """Why the pair of frames ``i`` and ``j`` cannot be used (``counts``: ``"3 matched, 0 consistent ..."``)."""
    return (f"frames {i} and {j} share too few feature matches: {counts} (need MIN_MATCHES = {MIN_MATCHES}): the frames show "
            "too little texture, too much blur, or different scenes")


# ----------------------------------------------------------------------------------------------
# the fit
# ----------------------------------------------------------------------------------------------


class _Fit:
    """The fit of a camera to the matches of some pairs, with one of :data:`RESIDUALS`."""

    def __init__(self, model: _FrameModel, params: _Params, focal_px: float):
        self.model, self.params, self.f = model, params, focal_px

    def objective(self, pairs, residual: str):
        """``fun(x) -> residuals`` over ``pairs`` (:data:`FIT_MATCHES`, :data:`FIT_TOTAL`)."""
        per_pair = max(MIN_MATCHES, min(FIT_MATCHES, FIT_TOTAL // max(len(pairs), 1)))
        sub = self.model.with_pairs([(i, j, s[k], d[k], w[k], q[k]) for (i, j, s, d, w, q) in pairs
                                     for k in [_spread(len(s), per_pair)]])
        if residual == "epipolar":
            ep = _Epipolar(sub, self.f)
            return lambda x: ep.residuals(self.params.camera_at(x))
        return lambda x: sub.residuals(self.params.camera_at(x))

    def errors(self, pairs, camera: Camera, residual: str) -> List[np.ndarray]:
        """Per pair, each match's residual length, pixels (not weighted), at ``camera``."""
        model = self.model.with_pairs(pairs)
        if residual == "epipolar":
            return [np.abs(r) for r in _Epipolar(model, self.f).pair_residuals(camera)]
        return [np.linalg.norm(p - d, axis=1) for p, (_, _, _, d, *_) in zip(model.predict(camera), pairs)]

    def run(self, pairs, starts: List[np.ndarray], residual: str, check_note: Optional[str] = None):
        """``(result, inlier pairs, inlier count per pair)``: the fit from the best of ``starts`` on
        the inliers (:func:`~torchdeblur.calibration.fit._inliers`) at the first start, refitted on
        the inliers at that fit; a pair keeps :data:`MIN_MATCHES` or is left out, and the inliers
        and counts are those at the refit. (Soft-L1 grows linearly: a quarter of wrong matches
        20-50 px off, fitted with the rest, moved the real video's gyro scale by 5 %.)"""
        def inliers_at(x):
            masks = _inliers(self.errors(pairs, self.params.camera_at(x), residual))
            kept = [(i, j, s[m], d[m], w[m], q[m]) for (i, j, s, d, w, q), m in zip(pairs, masks) if m.sum() >= MIN_MATCHES]
            return masks, kept

        _, first = inliers_at(starts[0])
        fun = self.objective(first or pairs, residual)
        if check_note is not None:
            _check_determined(fun, self.params, starts[0], "frames", check_note)
        res = min((_solve(fun, self.params, x, SOFT_L1_SCALE_PX) for x in starts), key=lambda r: r.cost)
        masks, kept = inliers_at(res.x)
        if kept:
            res = _solve(self.objective(kept, residual), self.params, res.x, SOFT_L1_SCALE_PX)
            masks, kept = inliers_at(res.x)
        return res, kept, [int(m.sum()) for m in masks]

    def choose(self, pairs, starts: List[np.ndarray], residual: str, check_note: Optional[str] = None):
        """:meth:`run` with ``residual``, or for ``"auto"`` with both, keeping the parallax-free fit
        where the data show parallax (:data:`PARALLAX_RATIO`, :data:`PARALLAX_MIN_PX`); returns
        ``(result, inlier pairs, counts, residual used, {residual: median error px})``."""
        if residual != "auto":
            res, kept, counts = self.run(pairs, starts, residual, check_note)
            return res, kept, counts, residual, {}
        fits = {r: self.run(pairs, starts, r, check_note if r == "rotation" else None) for r in ("rotation", "epipolar")}
        med = {}
        for r, (res, kept, _) in fits.items():
            e = self.errors(kept, self.params.camera_at(res.x), r) if kept else []
            med[r] = float(np.median(np.concatenate(e))) if e else float("inf")
        parallax = med["rotation"] > max(PARALLAX_MIN_PX, PARALLAX_RATIO * med["epipolar"])
        chosen = "epipolar" if parallax or not fits["rotation"][1] else "rotation"
        return (*fits[chosen], chosen, med)


def _blur_and_motion(model: _FrameModel, hs: np.ndarray, size: Tuple[int, int]) -> Tuple[float, np.ndarray]:
    """``(longest blur px, (N - 1,) median predicted motion px of each consecutive pair)`` on a 3 x 3 grid."""
    h, w = size
    gu, gv = np.meshgrid([0.1 * w, 0.5 * w, 0.9 * w], [0.1 * h, 0.5 * h, 0.9 * h], indexing="xy")
    uv = np.c_[gu.ravel(), gv.ravel()]
    blur = 0.0
    motion = []
    for k in range(len(hs)):
        x, p = model.direction(hs[k], uv)
        blur = max(blur, float(np.linalg.norm(np.diff(p, axis=1), axis=-1).sum(1).max()))
        if k + 1 < len(hs):
            c = np.einsum("s,nsi->ni", model.weights, model.path(hs[k + 1], x, uv[:, 1]))
            motion.append(float(np.median(np.linalg.norm(c - uv, axis=1))))
    return blur, np.array(motion)


def _scan(model, levels, camera: Camera, fit, search: float, factor: int) -> Tuple[Camera, np.ndarray, np.ndarray]:
    """``(camera at the best offset, coarse offsets, 1 - their mean alignment score)``: the
    time-offset scan (other values at the input), ``+-search`` in :data:`SCAN_COARSE_STEP` on the
    :data:`SCAN_POINTS` / 2 most textured points of each pair, then :data:`SCAN_STEP` around the
    best on :data:`SCAN_POINTS`, and a parabola through the best three."""
    n = len(levels)
    pairs = sorted({int(k) for k in np.linspace(0, n - 2, min(SCAN_PAIRS, n - 1)).round()})
    half = M.PASS_PATCH[0]
    points = {i: M.textured_points(levels[i][factor], half, SCAN_POINTS) for i in pairs}
    few = {i: M.textured_points(levels[i][factor], half, SCAN_POINTS // 2) for i in pairs}

    def score(off, pts):
        cam = replace(camera, time_offset=float(off))
        hs = model.homographies(cam)
        vals = [np.median(v) for i in pairs if len(pts[i])
                for v in [M.alignment_score(levels[i], levels[i + 1], model.predictor(hs, i, i + 1), pts[i], factor=factor,
                                            half=half)] if len(v)]
        return float(np.mean(vals)) if vals else np.nan

    if "time_offset" not in fit:
        return camera, np.array([camera.time_offset]), np.array([1.0 - score(camera.time_offset, points)])
    coarse = camera.time_offset + np.arange(-search, search + SCAN_COARSE_STEP / 2, SCAN_COARSE_STEP)
    coarse = coarse[np.abs(coarse - camera.time_offset) <= search + 1e-12]
    rough = np.array([score(o, few) for o in coarse])
    best = float(coarse[int(np.nanargmax(rough))]) if np.isfinite(rough).any() else camera.time_offset
    fine = best + np.arange(-SCAN_COARSE_STEP, SCAN_COARSE_STEP + SCAN_STEP / 2, SCAN_STEP)
    fine = fine[np.abs(fine - camera.time_offset) <= search + 1e-12]
    values = np.array([score(o, points) for o in fine])
    k = int(np.nanargmax(values)) if np.isfinite(values).any() else len(fine) // 2
    off = fine[k]
    if 0 < k < len(fine) - 1 and np.isfinite(values[k - 1:k + 2]).all():
        y0, y1, y2 = values[k - 1:k + 2]
        den = y0 - 2 * y1 + y2
        if den < 0:
            off += float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5)) * SCAN_STEP
    return replace(camera, time_offset=round(float(off), 6)), coarse, 1.0 - rough


def _match_pass(model, levels, camera: Camera, n: int, factor: int, half: int, refine, cross_blur: bool,
                corrections: Dict[int, tuple], windows, size) -> list:
    """One pass: ``[(i, i + 1, src, dst, weight, root, stats)]`` for every consecutive pair."""
    hs = model.homographies(camera)
    centre = np.array([(size[1] - 1) / 2.0, (size[0] - 1) / 2.0])
    scale = 0.5 * float(np.hypot(*size))
    _, motion = _blur_and_motion(model, hs, size)
    out = []
    for i in range(n - 1):
        corr = corrections.get(i)
        frac, px = windows[0] if corr is not None or len(windows) == 1 else windows[1]
        radius = int(np.ceil(frac * motion[i] / factor + px))
        predict = model.predictor(hs, i, i + 1, corr, centre, scale)
        m = M.match_pair(levels[i], levels[i + 1], predict, factor=factor, half=half, radius=radius, refine=refine,
                         cross_blur=cross_blur)
        out.append((i, i + 1, m["src"], m["dst"], m["weight"], m["root"], m))
    return out


def _pair_rows(fitter: _Fit, model: _FrameModel, pairs, skipped, camera: Camera, fitted: Camera, residual: str, index):
    """``(table, (errors before, after) per pair, (rms prediction error before, after))``: the rows
    of :attr:`Calibration.pairs` (frame indices as given), sorted by pair."""
    final = model.with_pairs(pairs)
    pred0, pred1 = final.predict(camera), final.predict(fitted)
    err0, err1 = fitter.errors(pairs, camera, residual), fitter.errors(pairs, fitted, residual)
    table = []
    for (i, j, s, d, *_), p0, p1, e0, e1 in zip(pairs, pred0, pred1, err0, err1):
        table.append({
            "i": int(index[i]), "j": int(index[j]), "matches": len(s),
            "measured_px": float(np.median(np.linalg.norm(d - s, axis=1))),
            "predicted_before_px": float(np.median(np.linalg.norm(p0 - s, axis=1))),
            "predicted_after_px": float(np.median(np.linalg.norm(p1 - s, axis=1))),
            "residual_before_px": float(np.sqrt(np.mean(e0 ** 2))), "residual_after_px": float(np.sqrt(np.mean(e1 ** 2))),
            "prediction_before_px": _point_rms(p0 - d), "prediction_after_px": _point_rms(p1 - d), "skipped": None,
        })
    nan = float("nan")
    for (i, j, count, counts) in skipped:
        table.append({"i": int(index[i]), "j": int(index[j]), "matches": count, "measured_px": nan, "predicted_before_px": nan,
                      "predicted_after_px": nan, "residual_before_px": nan, "residual_after_px": nan,
                      "prediction_before_px": nan, "prediction_after_px": nan, "skipped": counts})
    table.sort(key=lambda p: p["i"])
    prediction = tuple(_point_rms(np.concatenate([p - d for p, (_, _, _, d, *_) in zip(pred, pairs)])) for pred in (pred0, pred1))
    return table, (err0, err1), prediction


def _fit_frames(log, camera, frames, frame_times, exposure_time, fit, search, frame_times_at, residual, refine,
                cross_blur) -> Calibration:
    grey = _grey_frames(frames, camera)
    n = len(grey)
    if frame_times is None:
        raise InputValueError("`frame_times` must be given with `frames`: the exposure start of each frame's first row")
    if exposure_time is None:
        raise InputValueError("`exposure_time` must be given with `frames`, seconds")
    t = as_float64_array(frame_times, "frame_times", ndim=1)
    if t.shape != (n,):
        raise ShapeError(f"`frame_times` must have shape (N,) = ({n},), one per frame, got {t.shape}")
    check_increasing(t, "frame_times", " (the frames must be given in the order they were taken)")
    exposure_time = check_positive(exposure_time, "exposure_time", strict=False)
    t = exposure_start(t, exposure_time, frame_times_at)
    index = _covered_frames(log, camera, t, exposure_time, search)
    grey, t = [grey[k] for k in index], t[index]
    n = len(grey)
    size = camera.image_size
    model = _FrameModel(log, camera, t, exposure_time)
    blur, _ = _blur_and_motion(model, model.homographies(camera), size)
    first, second, fine = M.match_levels(size, blur)
    if not refine:
        fine = None
    wanted = sorted({first, second} | ({fine} if fine else set()))
    levels = [{f: M.downscale(g, f) for f in wanted} for g in grey]
    del grey
    params = _Params(camera, fit)
    fitter = _Fit(model, params, camera.focal_px)

    # 0. scan, 1. pass 1 and a first fit
    start_cam, offsets, scan = _scan(model, levels, camera, fit, search, first)
    pass1 = _match_pass(model, levels, start_cam, n, first, M.PASS_PATCH[0], None, cross_blur, {}, PASS_WINDOW[:1], size)
    usable = [p[:6] for p in pass1 if len(p[2]) >= MIN_MATCHES]
    if not usable:
        reasons = "; ".join(_too_few(index[i], index[j], f"{len(s)} matched, 0 consistent with the motion")
                            for (i, j, s, *_) in pass1)
        raise CalibrationError(reasons if n == 2 else f"none of the {n - 1} frame pairs can be used: {reasons}")
    x_start = params.x0()
    if "time_offset" in fit:
        x_start = params.with_first_row_offset(x_start, start_cam.time_offset)
    measured = np.concatenate([np.linalg.norm(d - s, axis=1) for (_, _, s, d, *_) in usable])
    note = f"the matched features move by {np.median(measured):.3g} px (median) between frames"
    starts = [x_start]
    if "readout_time" in fit:  # the readout's basin is narrow when started far from it: start at a few
        for extra in READOUT_STARTS:
            x = x_start.copy()
            x[fit.index("readout_time")] += extra / UNIT["readout_time"]
            starts.append(x)
    res1, inl1, _, used1, _ = fitter.choose(usable, starts, residual, note)
    cam1 = params.camera_at(res1.x)

    # 2. corrections, 3. pass 2, 4. the final fit
    hs1 = model.homographies(cam1)
    centre = np.array([(size[1] - 1) / 2.0, (size[0] - 1) / 2.0])
    scale = 0.5 * float(np.hypot(*size))
    corrections = {}
    for (i, j, s, d, *_) in inl1:
        if len(s) >= MIN_CORRECTION:
            corrections[i] = M.pair_correction(s, d, model.predictor(hs1, i, j)(s)[0], centre, scale)
    pass2 = _match_pass(model, levels, cam1, n, second, M.PASS_PATCH[1], fine, cross_blur, corrections,
                        (PASS_WINDOW[1], UNCORRECTED_WINDOW), size)
    candidates = [p[:6] for p in pass2 if len(p[2]) >= MIN_MATCHES]
    if not candidates:
        candidates = inl1
    res, pairs, inlier_counts, used, medians = fitter.choose(candidates, [res1.x], residual)
    fitted_cam = params.camera_at(res.x)
    counts = dict(zip([p[0] for p in candidates], inlier_counts))
    skipped = []
    for (i, j, s, *_) in pass2:
        if counts.get(i, 0) < MIN_MATCHES:
            skipped.append((i, j, counts.get(i, 0), f"{len(s)} matched, {counts.get(i, 0)} consistent with the motion"))
    if not pairs:
        reasons = "; ".join(_too_few(index[i], index[j], c) for (i, j, _, c) in skipped)
        raise CalibrationError(reasons if n == 2 else f"none of the {n - 1} frame pairs can be used: {reasons}")
    for (i, j, _, c) in skipped:  # the other pairs fit: leave these out, and say so
        warnings.warn(f"{_too_few(index[i], index[j], c)}; the pair is left out of the fit ({len(pairs)} of {n - 1} pairs used)",
                      TorchDeblurWarning, stacklevel=3)

    # what was found, on the final inliers
    fun = fitter.objective(pairs, used)
    r_init, r_after = fun(params.x0()), fun(res.x)
    improved = _soft_l1(r_after, SOFT_L1_SCALE_PX) < (1 - IMPROVEMENT) * _soft_l1(r_init, SOFT_L1_SCALE_PX)
    dof = r_after.size - res.x.size - (2 * len(pairs) if used == "epipolar" else 0)
    cov = _covariance(res, dof)
    table, (err0, err1), prediction = _pair_rows(fitter, model, pairs, skipped, camera, fitted_cam, used, index)
    e0, e1 = np.concatenate(err0), np.concatenate(err1)
    meta = {"matches": int(sum(len(p[2]) for p in pairs)), "skipped_pairs": [(int(index[i]), int(index[j])) for (i, j, *_) in skipped],
            "frames_used": [int(k) for k in index], "residual": used, "residual_asked": residual,
            "median_errors_px": medians, "first_residual": used1, "frame_times_at": frame_times_at,
            "levels": (first, second, fine), "blur_px": blur, "prediction_px": prediction,
            "median_residual_px": (float(np.median(e0)), float(np.median(e1))),
            "pass1_matches": {(int(index[i]), int(index[j])): len(s) for (i, j, s, *_) in pass1},
            "pass2_matches": {(int(index[i]), int(index[j])): len(s) for (i, j, s, *_) in pass2},
            "corrected_pairs": len(corrections), "first_fit": cam1}
    return _result(camera, fitted_cam, params, res, cov, float(np.sqrt(np.mean(e0 ** 2))), float(np.sqrt(np.mean(e1 ** 2))),
                   improved, table, (offsets, scan), "frames", meta)


__all__ = ["FIT_MATCHES", "FIT_TOTAL", "FRAME_TIMES_AT", "MIN_CORRECTION", "MIN_MATCHES", "PARALLAX_MIN_PX", "PARALLAX_RATIO",
           "PASS_WINDOW", "READOUT_ALLOWANCE",
           "READOUT_STARTS", "RESIDUALS", "SCAN_COARSE_STEP", "SCAN_PAIRS", "SCAN_POINTS", "SOFT_L1_SCALE_PX",
           "UNCORRECTED_WINDOW"]
