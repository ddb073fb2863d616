"""Gyro-guided matching between two blurred frames: cross-blurred patch correlation on a grid.

Feature detectors find almost nothing in frames blurred by 100 px or more (ORB: 0-3 matches
per pair of the real iPhone video, SIFT on contrast-equalised frames 17-23 usable pairs of 55).
What does work uses the gyro twice: to say where each patch went, and what blur each frame
gave it. Around each point of a grid over frame ``a`` (:func:`match_pair`):

1. the predicted position in frame ``b`` and the local affine map ``J`` from ``a`` to ``b``
   (forward differences of the prediction: roll, rolling-shutter shear);
2. the patch of ``a`` is blurred with ``b``'s predicted PSF (expressed in ``a``'s coordinates),
   the window of ``b`` around the prediction is resampled into ``a``'s coordinates through
   ``J`` and blurred with ``a``'s PSF: both are then ``scene * k_a * k_b``, whatever the blurs;
3. normalised cross-correlation over the window, a parabolic sub-pixel peak, accepted on the
   peak value (:data:`MIN_NCC`), its curvature ratio (:data:`MIN_CURVATURE_RATIO`: edges slide
   along themselves), its margin over the best value away from it (:data:`MIN_MARGIN`) and the
   template's contrast (:data:`MIN_STD`); weighted by the first two (:func:`match_weight`);
4. optionally refined at a finer level in a window of :data:`REFINE_RADIUS` pixels there.

The work runs at block-mean levels of the frames (:func:`match_levels`): the coarsest from the
image size and the blur, so that the blur and the search window stay a few level pixels wide.
:func:`alignment_score` is the same correlation in a window of a few pixels, without matching:
how well a calibration hypothesis predicts a pair, for a scan of the time offset.

Predictions come as a function ``predict(uv_a) -> (uv_b, path_a, path_b)``: for blur centroids
``uv_a`` ``(n, 2)`` in frame ``a`` (full-resolution pixels), the predicted blur centroids in
``b`` ``(n, 2)`` and the blur paths of those scene points over each exposure ``(n, S, 2)``
(time-uniform samples, trapezoid-weighted as :class:`~torchdeblur.calibration.model._FrameModel`'s).

Convention:
    ``(u, v)`` = (column, row), integer pixel centres (DESIGN section 3). Level ``f`` pixel
    ``u_l`` covers full-resolution pixels ``f u_l ... f u_l + f - 1``: its centre is
    ``f u_l + (f - 1) / 2`` (:func:`to_full`). PSFs are true-convolution kernels,
    ``b(x) = sum_s w_s I(x - d_s)``, zero displacement on the centre pixel.

References:
    Lewis, "Fast normalized cross-correlation", Vision Interface 1995 (the NCC of
    ``skimage.feature.match_template``).
    Flusser, Suk, "Degraded image analysis: an invariant approach", IEEE TPAMI 20(6), 1998, and
    Paramanand, Rajagopalan, "Non-uniform motion deblurring for bilayer scenes", CVPR 2013
    (comparing ``I_1 * k_2`` with ``I_2 * k_1``: blur-invariant registration).
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Tuple

import numpy as np

LEVEL_MIN_SIZE = 64
"""Fewest pixels on the short side of the coarsest level (1920 x 1440 -> 1/16, 120 x 90)."""

LEVEL_MAX_BLUR = 24.0
"""Longest predicted blur, level pixels, at the coarsest level: a longer one makes it coarser
(down to :data:`LEVEL_MIN_SIZE` / 2 pixels on the short side)."""

GRID_POINTS = 300
"""About how many grid points a pass places on a frame (the grid step follows, 4 to 8 level px)."""

PASS_PATCH = (5, 8)
"""Half-sizes, level pixels, of the patches of the first and the second pass."""

MIN_NCC = 0.6
"""Lowest accepted peak normalised cross-correlation."""

MIN_CURVATURE_RATIO = 0.05
"""Lowest accepted ratio of the small to the large eigenvalue of the peak's negative Hessian
(near 0 on an edge, where the match slides along it; near 1 at a corner)."""

MIN_MARGIN = 0.02
"""Lowest accepted margin of the peak over the best value outside +-2 pixels of it."""

MIN_STD = 0.01
"""Lowest accepted standard deviation of the blurred template (values in [0, 1])."""

REFINE_RADIUS = 2
"""Search half-width, pixels of the finer level, of the refinement."""

REFINE_MAX_BLUR = 48.0
"""Longest blur, level pixels, the refinement takes on; a match with a longer one keeps its
coarse position."""

MIN_VALID = 0.3
"""Fewest of the window's offsets whose patch lies inside frame ``b``."""

MAX_KERNEL = 96
"""Longest blur displacement, level pixels, a patch is correlated with (a longer prediction is
refused: it would not fit the window, and says the prediction is wrong)."""

MAX_AREA_CHANGE = 4.0
"""Largest change of area (``|det J|`` or its inverse) of the local map from ``a`` to ``b`` a
point is correlated under (consecutive frames of a hand-held camera change scale by a few %)."""

Predict = Callable[[np.ndarray], Tuple[np.ndarray, np.ndarray, np.ndarray]]


# ----------------------------------------------------------------------------------------------
# levels
# ----------------------------------------------------------------------------------------------


def downscale(image: np.ndarray, factor: int) -> np.ndarray:
    """Block mean of ``image`` ``(H, W)`` over ``factor`` x ``factor`` blocks, ``(H // f, W // f)`` float32
    (the rows and columns past the last whole block are left out)."""
    img = np.asarray(image, dtype=np.float32)
    if factor == 1:
        return img
    h, w = (s - s % factor for s in img.shape)
    return img[:h, :w].reshape(h // factor, factor, w // factor, factor).mean(axis=(1, 3), dtype=np.float64).astype(np.float32)


def to_level(uv: np.ndarray, factor: int) -> np.ndarray:
    """Full-resolution ``(u, v)`` ``(..., 2)`` to level-``factor`` coordinates."""
    return (np.asarray(uv, dtype=np.float64) - (factor - 1) / 2.0) / factor


def to_full(uv: np.ndarray, factor: int) -> np.ndarray:
    """Level-``factor`` ``(u, v)`` ``(..., 2)`` to full-resolution coordinates."""
    return np.asarray(uv, dtype=np.float64) * factor + (factor - 1) / 2.0


def match_levels(image_size: Tuple[int, int], blur_px: float) -> Tuple[int, int, Optional[int]]:
    """``(first, second, refine)``: the block-mean factors of the two passes and of the refinement.

    The first pass runs at the coarsest level whose short side keeps :data:`LEVEL_MIN_SIZE`
    pixels, coarser still (to half that) while the longest blur ``blur_px`` (full-resolution
    pixels) exceeds :data:`LEVEL_MAX_BLUR` level pixels; the second at twice its resolution;
    the refinement at twice the second's, or ``None`` where the second is already full
    resolution.

    Example:
        >>> match_levels((1440, 1920), blur_px=250.0), match_levels((96, 128), blur_px=3.0)
        ((16, 8, 4), (1, 1, None))
        >>> match_levels((360, 480), blur_px=10.0), match_levels((360, 480), blur_px=300.0)
        ((4, 2, 1), (8, 4, 2))
    """
    short = min(image_size)
    first = 1
    while short / (2 * first) >= LEVEL_MIN_SIZE:
        first *= 2
    while blur_px / first > LEVEL_MAX_BLUR and short / (2 * first) >= LEVEL_MIN_SIZE / 2:
        first *= 2
    second = max(first // 2, 1)
    return first, second, (second // 2 if second > 1 else None)


def grid_points(shape: Tuple[int, int], half: int) -> np.ndarray:
    """``(n, 2)`` level ``(u, v)`` of a grid of about :data:`GRID_POINTS` points over a level of
    ``shape`` ``(h, w)``, ``half + 2`` pixels from the border."""
    h, w = shape
    lo = half + 2
    step = int(np.clip(round(np.sqrt(max(h - 2 * lo, 1) * max(w - 2 * lo, 1) / GRID_POINTS)), 4, 8))
    gu, gv = np.meshgrid(np.arange(lo, w - lo, step), np.arange(lo, h - lo, step), indexing="xy")
    return np.c_[gu.ravel(), gv.ravel()].astype(np.float64)


# ----------------------------------------------------------------------------------------------
# PSFs and correlation
# ----------------------------------------------------------------------------------------------


def densify(path: np.ndarray, step: float = 0.5) -> np.ndarray:
    """The time-uniform path ``(S, 2)`` resampled linearly to samples at most ``step`` pixels apart."""
    if len(path) < 2:
        return path
    seg = float(np.linalg.norm(np.diff(path, axis=0), axis=1).max())
    m = int(np.ceil(seg / step))
    if m <= 1:
        return path
    s = np.linspace(0.0, len(path) - 1.0, (len(path) - 1) * m + 1)
    i = np.minimum(s.astype(int), len(path) - 2)
    f = (s - i)[:, None]
    return (1 - f) * path[i] + f * path[i + 1]


def psf_kernel(offsets: np.ndarray) -> np.ndarray:
    """``(2 r + 1, 2 r + 1)`` kernel of the displacements ``offsets`` ``(S, 2)`` ``(du, dv)``
    (time-uniform, trapezoid-weighted), each split bilinearly over its four pixels; entry
    ``[r + dv, r + du]`` holds displacement ``(du, dv)`` (a true-convolution kernel), sum 1.

    Example:
        >>> k = psf_kernel(np.array([[0.0, 0.0], [2.0, 0.0]]))   # 2 px to the right, over the exposure
        >>> k.shape, float(k.sum()), np.round(k[3], 3).tolist()   # row r = 3: no vertical motion
        ((7, 7), 1.0, [0.0, 0.0, 0.0, 0.25, 0.5, 0.25, 0.0])
    """
    d = densify(np.asarray(offsets, dtype=np.float64))
    wt = np.full(len(d), 1.0 / max(len(d) - 1, 1))
    if len(d) > 1:
        wt[[0, -1]] *= 0.5
    else:
        wt[:] = 1.0
    r = int(np.ceil(np.abs(d).max(initial=0.0))) + 1
    side = 2 * r + 1
    x, y = d[:, 0] + r, d[:, 1] + r
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    cols = np.minimum(x0[None] + _DX[:, None], 2 * r).astype(int)  # (4, S'): the four pixels of each sample
    rows = np.minimum(y0[None] + _DY[:, None], 2 * r).astype(int)
    val = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]) * wt
    return np.bincount((rows * side + cols).ravel(), weights=val.ravel(), minlength=side * side).reshape(side, side)


_DX, _DY = np.array([0.0, 1.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0, 1.0])


SPARSE_TAPS = 64
"""Kernels with at most this many non-zero taps are applied as sums of shifted copies (else by FFT)."""


def _convolve_valid(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The true convolution of ``image`` with ``kernel``, ``"valid"`` part, float32."""
    kh, kw = kernel.shape
    oh, ow = image.shape[0] - kh + 1, image.shape[1] - kw + 1
    ky, kx = np.nonzero(kernel)
    if len(ky) > SPARSE_TAPS:
        from scipy.signal import fftconvolve

        return fftconvolve(image, kernel, mode="valid").astype(np.float32)
    out = np.zeros((oh, ow), dtype=np.float32)
    for y, x in zip(ky, kx):  # out[i, j] = sum_k K[k] I[i + kh - 1 - ky, j + kw - 1 - kx]
        out += np.float32(kernel[y, x]) * image[kh - 1 - y:kh - 1 - y + oh, kw - 1 - x:kw - 1 - x + ow]
    return out


def _ncc(window: np.ndarray, template: np.ndarray) -> np.ndarray:
    """``(m - p + 1, m - p + 1)`` normalised cross-correlation of ``template`` ``(p, p)`` at every
    position inside ``window`` ``(m, m)`` (0 where the window is flat)."""
    from numpy.lib.stride_tricks import sliding_window_view

    t = template - template.mean()
    sw = sliding_window_view(window, template.shape)
    num = np.einsum("ijkl,kl->ij", sw, t, optimize=False)
    mean = sw.mean(axis=(2, 3))
    var = np.maximum((sw * sw).mean(axis=(2, 3)) - mean * mean, 0.0)
    den = np.sqrt(var * (t * t).mean()) * t.size
    return np.where(den > 1e-12, num / np.maximum(den, 1e-12), 0.0)


def _sample(image: np.ndarray, u0: float, v0: float, half: int, jac: Optional[np.ndarray] = None) -> np.ndarray:
    """``(2 half + 1, 2 half + 1)`` of ``image`` on the grid ``(u0, v0) + J (du, dv)``, ``|du|, |dv| <= half``
    (bilinear, edge values outside; a whole-pixel slice where that is exact)."""
    h, w = image.shape
    if jac is None and float(u0).is_integer() and float(v0).is_integer() and half <= u0 < w - half and half <= v0 < h - half:
        return image[int(v0) - half:int(v0) + half + 1, int(u0) - half:int(u0) + half + 1]
    from scipy.ndimage import map_coordinates

    o = np.arange(-half, half + 1, dtype=np.float64)
    gu, gv = np.meshgrid(o, o, indexing="xy")
    if jac is not None:
        gu, gv = jac[0, 0] * gu + jac[0, 1] * gv, jac[1, 0] * gu + jac[1, 1] * gv
    return map_coordinates(image, [v0 + gv, u0 + gu], order=1, mode="nearest")


def _peak(c: np.ndarray) -> Tuple[float, float, float]:
    """``(row, col, value)`` of the maximum of ``c``, refined by a separable parabola (+-0.5)."""
    iy, ix = np.unravel_index(int(np.argmax(c)), c.shape)
    out = []
    for axis, i, n in ((0, iy, c.shape[0]), (1, ix, c.shape[1])):
        shift = 0.0
        if 0 < i < n - 1:
            a, b, d = (c[i + k, ix] if axis == 0 else c[iy, i + k] for k in (-1, 0, 1))
            den = a - 2 * b + d
            shift = float(np.clip(0.5 * (a - d) / den, -0.5, 0.5)) if den < 0 else 0.0
        out.append(i + shift)
    return out[0], out[1], float(c[iy, ix])


def _peak_quality(c: np.ndarray, iy: int, ix: int, exclude: int = 2) -> Tuple[float, float, np.ndarray]:
    """``(best value outside +-exclude of the peak, curvature ratio at the peak, the peak's negative
    Hessian (2, 2) in (u, v))``."""
    m = c.copy()
    m[max(0, iy - exclude):iy + exclude + 1, max(0, ix - exclude):ix + exclude + 1] = -np.inf
    second = float(m.max()) if np.isfinite(m).any() else -1.0
    hyy = c[iy - 1, ix] - 2 * c[iy, ix] + c[iy + 1, ix]
    hxx = c[iy, ix - 1] - 2 * c[iy, ix] + c[iy, ix + 1]
    hxy = 0.25 * (c[iy + 1, ix + 1] - c[iy + 1, ix - 1] - c[iy - 1, ix + 1] + c[iy - 1, ix - 1])
    hess = -np.array([[hxx, hxy], [hxy, hyy]])
    ev = np.linalg.eigvalsh(hess)
    return second, (float(ev[0] / ev[1]) if ev[1] > 1e-12 else 0.0), hess


def _correlate(a, b, ua, cb, jac, off_a, off_b, half, radius, cross_blur, strict=True):
    """One grid point at one level: ``(offset (2,), ncc, second, ratio, std, hessian (2, 2))`` or ``None``.

    ``ua``: the point in level ``a``; ``cb``: its predicted position in level ``b``; ``jac``
    ``(2, 2)``: the local map from ``a`` to ``b``; ``off_a``, ``off_b`` ``(S, 2)``: each frame's
    blur path minus its centroid, level pixels, in that frame's coordinates. ``offset`` is the
    match's displacement from the prediction in ``a``'s coordinates (``dst = cb + jac @ offset``).
    ``None``: the patch leaves ``a``, too little of the window lies in ``b``, a flat template, or
    (``strict``) a peak on the window's edge. Not ``strict``: the best value wherever it lies.
    """
    h, w = a.shape
    if ua[0] - half < 0 or ua[1] - half < 0 or ua[0] + half > w - 1 or ua[1] + half > h - 1:
        return None
    det = float(np.linalg.det(jac)) if np.isfinite(jac).all() else 0.0
    if not 1.0 / MAX_AREA_CHANGE <= abs(det) <= MAX_AREA_CHANGE or not np.isfinite(cb).all():
        return None
    if cross_blur:
        if max(np.abs(off_a).max(initial=0.0), np.abs(off_b @ np.linalg.inv(jac).T).max(initial=0.0)) > MAX_KERNEL:
            return None
        ka, kb = psf_kernel(off_a), psf_kernel(off_b @ np.linalg.inv(jac).T)  # b's PSF in a's coordinates
    else:
        ka = kb = np.ones((1, 1))
    ra, rb = ka.shape[0] // 2, kb.shape[0] // 2
    template = _convolve_valid(_sample(a, ua[0], ua[1], half + rb), kb)
    std = float(template.std())
    if std < 1e-4:
        return None
    d = np.arange(-radius, radius + 1, dtype=np.float64)
    du, dv = np.meshgrid(d, d, indexing="xy")
    ok = np.ones(du.shape, bool)
    for cu in (-half, half):  # the patch's footprint in b must lie inside b
        for cv in (-half, half):
            x = cb[0] + jac[0, 0] * (du + cu) + jac[0, 1] * (dv + cv)
            y = cb[1] + jac[1, 0] * (du + cu) + jac[1, 1] * (dv + cv)
            ok &= (x >= 0) & (y >= 0) & (x <= b.shape[1] - 1) & (y <= b.shape[0] - 1)
    if ok.mean() < MIN_VALID or (not ok[radius, radius] and ok.sum() < 9):
        return None
    window = _convolve_valid(_sample(b, cb[0], cb[1], half + radius + ra, jac), ka)
    c = np.where(ok, _ncc(window, template), -1.0)
    iy, ix, value = _peak(c)
    if not strict:
        return np.array([ix - radius, iy - radius]), value, -1.0, 1.0, std, None
    iyr, ixr = int(round(iy)), int(round(ix))
    if iyr in (0, 2 * radius) or ixr in (0, 2 * radius) or not ok[iyr - 1:iyr + 2, ixr - 1:ixr + 2].all():
        return None  # a peak on the edge of the window or of its valid part is no located maximum
    second, ratio, hess = _peak_quality(c, iyr, ixr)
    return np.array([ix - radius, iy - radius]), value, second, ratio, std, hess


def local_affine(predict: Predict, uv: np.ndarray, step: float = 8.0) -> np.ndarray:
    """``(n, 2, 2)``: ``d uv_b / d uv_a`` of ``predict`` at ``uv`` ``(n, 2)``, forward differences of ``step`` px."""
    c0 = predict(uv)[0]
    cu = predict(uv + [step, 0.0])[0]
    cv = predict(uv + [0.0, step])[0]
    return np.stack([(cu - c0) / step, (cv - c0) / step], axis=-1)


def root_information(hess: np.ndarray, jac: np.ndarray) -> np.ndarray:
    """``(2, 2)`` square root ``L`` of a match's information in frame ``b``'s pixels, its larger
    singular value 1: ``L^T L`` is proportional to ``J^-T H J^-1``, the correlation peak's
    negative Hessian ``hess`` (in ``a``'s coordinates, where ``dst = cb + J offset``) carried into
    ``b``'s. A blurred patch is located well across its blur and poorly along it (the peak is a
    ridge there): ``L r`` weighs each component of a residual ``r`` by how well it was measured
    (Lucas, Kanade, "An iterative image registration technique", IJCAI 1981: the structure tensor)."""
    ji = np.linalg.inv(jac)
    info = ji.T @ hess @ ji
    ev, vec = np.linalg.eigh(0.5 * (info + info.T))
    ev = np.clip(ev, MIN_CURVATURE_RATIO * max(ev[1], 1e-12), None)
    return np.diag(np.sqrt(ev / ev[1])) @ vec.T


def match_weight(ncc: float, ratio: float) -> float:
    """A match's weight in (0, 1]: ``clip((ncc - MIN_NCC) / (1 - MIN_NCC), 0.05, 1) * min(1, ratio / 0.3)``."""
    return float(np.clip((ncc - MIN_NCC) / (1.0 - MIN_NCC), 0.05, 1.0) * min(1.0, ratio / 0.3))


# ----------------------------------------------------------------------------------------------
# matching a pair
# ----------------------------------------------------------------------------------------------


def match_pair(levels_a: Dict[int, np.ndarray], levels_b: Dict[int, np.ndarray], predict: Predict, *, factor: int,
               half: int, radius: int, refine: Optional[int] = None, cross_blur: bool = True) -> dict:
    """Gridded, gyro-guided, cross-blurred NCC matches from frame ``a`` to frame ``b``.

    Args:
        levels_a, levels_b: block-mean levels of each frame, ``{factor: (H // factor, W // factor)}``.
        predict: see the module docstring.
        factor: the level to match at.
        half: patch half-size, level pixels.
        radius: search half-width around the prediction, level pixels.
        refine: a finer level to refine each match at (:data:`REFINE_RADIUS`), or ``None``.
        cross_blur: blur each side with the other frame's predicted PSF (else plain NCC).

    Returns:
        dict: ``src``, ``dst`` ``(n, 2)`` full-resolution blur centroids in ``a`` and ``b``;
        ``weight`` ``(n,)`` (:func:`match_weight`); ``root`` ``(n, 2, 2)`` (:func:`root_information`,
        at the finest level that located the match); ``grid`` (points tried) and the count of each
        reason a point was refused (``border``, ``flat``, ``low_ncc``, ``edge``, ``ambiguous``,
        ``refine_lost``).
    """
    a, b = levels_a[factor], levels_b[factor]
    ua_l = grid_points(a.shape, half)
    ua = to_full(ua_l, factor)
    cb, pa, pb = predict(ua)
    jac = local_affine(predict, ua)
    src, dst, weight, root = [], [], [], []
    stats = dict.fromkeys(("border", "flat", "low_ncc", "edge", "ambiguous", "refine_lost"), 0)
    for n in range(len(ua)):
        off_a, off_b = pa[n] - pa[n].mean(0), pb[n] - pb[n].mean(0)
        out = _correlate(a, b, ua_l[n], to_level(cb[n], factor), jac[n], off_a / factor, off_b / factor, half, radius,
                         cross_blur)
        if out is None:
            stats["border"] += 1
            continue
        off, ncc, second, ratio, std, hess = out
        why = ("flat" if std < MIN_STD else "low_ncc" if ncc < MIN_NCC else "edge" if ratio < MIN_CURVATURE_RATIO
               else "ambiguous" if ncc - second < MIN_MARGIN else None)
        if why:
            stats[why] += 1
            continue
        d = to_full(to_level(cb[n], factor) + jac[n] @ off, factor)
        blur = max(np.abs(off_a).max(initial=0.0), np.abs(off_b).max(initial=0.0))
        if refine is not None and blur / refine <= REFINE_MAX_BLUR:
            fine = _correlate(levels_a[refine], levels_b[refine], to_level(ua[n], refine), to_level(d, refine), jac[n],
                              off_a / refine, off_b / refine, int(round(half * factor / refine)), REFINE_RADIUS, cross_blur)
            if fine is None or fine[1] < MIN_NCC:
                stats["refine_lost"] += 1
                continue
            d = to_full(to_level(d, refine) + jac[n] @ fine[0], refine)
            ncc, hess = fine[1], fine[5]
        src.append(ua[n])
        dst.append(d)
        weight.append(match_weight(ncc, ratio))
        root.append(root_information(hess, jac[n]))
    return dict(src=np.array(src, dtype=np.float64).reshape(-1, 2), dst=np.array(dst, dtype=np.float64).reshape(-1, 2),
                weight=np.array(weight, dtype=np.float64), root=np.array(root, dtype=np.float64).reshape(-1, 2, 2),
                grid=len(ua), **stats)


def alignment_score(levels_a: Dict[int, np.ndarray], levels_b: Dict[int, np.ndarray], predict: Predict, points: np.ndarray,
                    *, factor: int, half: int, radius: int = 2, cross_blur: bool = True) -> np.ndarray:
    """``(m,)`` the peak cross-blurred NCC within ``radius`` level pixels of the prediction, at the
    level ``points`` ``(n, 2)`` of ``a`` that stay inside both frames (no matching, no acceptance
    tests): how well a calibration hypothesis predicts the pair."""
    a, b = levels_a[factor], levels_b[factor]
    ua = to_full(points, factor)
    cb, pa, pb = predict(ua)
    jac = local_affine(predict, ua)
    out = []
    for n in range(len(ua)):
        r = _correlate(a, b, points[n], to_level(cb[n], factor), jac[n], (pa[n] - pa[n].mean(0)) / factor,
                       (pb[n] - pb[n].mean(0)) / factor, half, radius, cross_blur, strict=False)
        if r is not None:
            out.append(r[1])
    return np.array(out, dtype=np.float64)


def textured_points(level: np.ndarray, half: int, count: int) -> np.ndarray:
    """``(<= count, 2)`` level grid points (:func:`grid_points`) whose patches have the most contrast."""
    pts = grid_points(level.shape, half)
    std = np.array([level[int(v) - half:int(v) + half + 1, int(u) - half:int(u) + half + 1].std() for u, v in pts])
    keep = np.sort(np.argsort(-std, kind="stable")[:count])
    return pts[keep[std[keep] >= MIN_STD]]


# ----------------------------------------------------------------------------------------------
# a smooth correction of a pair's prediction (for the second pass)
# ----------------------------------------------------------------------------------------------


def pair_correction(src: np.ndarray, dst: np.ndarray, predicted: np.ndarray, centre: np.ndarray, scale: float,
                    iterations: int = 5, soft_px: float = 4.0) -> Tuple[np.ndarray, float]:
    """``(A (2, 3), kappa)``: what the gyro's rotation-only prediction of a pair misses.

    ``A`` is a robust affine field of ``dst - predicted`` over ``((uv - centre) / scale, 1)``
    (IRLS, soft-L1 at ``soft_px``), the prediction error a fit of three numbers leaves (parallax,
    the per-frame timing jitter); ``kappa`` the median excess of the measured motion along the
    predicted one (parallax of a camera that turns about a point behind it makes the image move
    ``1 + kappa`` times as far, and blurs it as much longer), clipped to [-0.3, 0.5]. Inputs
    ``(n, 2)`` full-resolution pixels.
    """
    r = dst - predicted
    x = np.c_[(src - centre) / scale, np.ones(len(src))]
    w = np.ones(len(src))
    a = np.zeros((2, 3))
    for _ in range(iterations):
        a = np.linalg.lstsq(x * w[:, None], r * w[:, None], rcond=None)[0].T
        w = 1.0 / np.sqrt(1.0 + (np.linalg.norm(r - x @ a.T, axis=1) / soft_px) ** 2)
    motion = predicted - src
    kappa = float(np.clip(np.median(np.sum(r * motion, 1) / np.maximum(np.sum(motion ** 2, 1), 1.0)), -0.3, 0.5))
    return a, kappa


__all__ = ["GRID_POINTS", "LEVEL_MAX_BLUR", "LEVEL_MIN_SIZE", "MIN_CURVATURE_RATIO", "MIN_MARGIN", "MIN_NCC", "MIN_STD",
           "MAX_AREA_CHANGE", "MAX_KERNEL", "MIN_VALID", "PASS_PATCH", "REFINE_MAX_BLUR", "REFINE_RADIUS", "SPARSE_TAPS", "alignment_score", "downscale", "local_affine",
           "match_levels", "match_pair", "match_weight", "root_information", "pair_correction", "psf_kernel", "textured_points", "to_full",
           "to_level"]
