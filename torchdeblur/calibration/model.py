"""What the gyro predicts between the frames of a burst, for a camera: blur paths, centroids, rays.

:class:`_FrameModel` gives, for a camera (time offset, readout, gyro scale, ``cam_R_imu``), each
frame's homographies ``K R(t)^T K^-1`` over its exposure at a few rows (rolling shutter), and
from them, for a blur centroid in one frame, the scene direction it belongs to, its blur path in
every frame and its centroid there. Two residuals of matches ``(src in frame i, dst in frame j)``
come from it:

- rotation-only (:meth:`_FrameModel.residuals`): the predicted minus the measured ``dst``,
  ``(2 n,)`` pixels. Exact when the camera only turns (or the scene is far); a camera that also
  moves adds parallax, which a fit of the gyro scale takes for rotation (the real iPhone video:
  gyro_scale 1.16 where the gyro is right within about 1 %);
- parallax-free (:class:`_Epipolar`): each match's distance to its epipolar plane, ``(n,)``
  pixels, the translation direction of each pair solved in closed form (variable projection):
  depth drops out, only the rotation is tested.

Convention:
    A scene direction is a homogeneous pixel of the ``t0`` view (``t0`` = the start of the
    burst's span); its ray in the ``t0`` camera frame is ``K^-1 x``. Row ``v`` of frame ``k``
    is exposed over ``[frame_times[k] + time_offset + readout_time v / (H - 1), ... +
    exposure_time]`` on the log's clock.

References:
    Hartley, Zisserman, "Multiple View Geometry in Computer Vision", 2nd ed., 2004, ch. 9
    (the epipolar constraint) and Golub, Pereyra, "Separable nonlinear least squares: the
    variable projection method and its applications", Inverse Problems 19, 2003.
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np

from ..errors import ExposureError
from ..motion.camera import Camera
from ..motion.motion import Motion, Trajectory, homography_matrices

ROW_KNOTS = 9
"""Rows at which each frame's homographies are computed (interpolated linearly between them)."""

EXPOSURE_SAMPLES = 9
"""Time samples over each exposure (trapezoid weights: a box exposure)."""

CENTROID_ITERATIONS = 3
"""Fixed-point steps from a blur centroid back to its scene direction."""

EPIPOLE_MIN_DEG = 3.0
"""Matches within this angle of a pair's epipole have their residual scaled as if they lay at it
(the plane through a ray and the baseline is undefined at the epipole)."""

EPIPOLAR_SOFT_PX = 2.0
"""Residual, pixels, beyond which a match counts less in its pair's translation direction."""


class _FrameModel:
    """Predicted positions of matches for a camera: ``H_ij = K R_j^T R_i K^-1`` per row.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog`.
        camera: the camera (its ``image_size`` and ``K``; the fitted values come with each call).
        frame_times: ``(N,)`` exposure starts of each frame's first row, camera clock, seconds.
        exposure_time: seconds.
        pairs: list of ``(i, j, src (n, 2), dst (n, 2), weight (n,), root (n, 2, 2))``, the matches
            of frames ``i`` and ``j`` (indices into ``frame_times``), full-resolution blur
            centroids, with a weight and the square root of each one's information
            (:func:`~torchdeblur.calibration.matching.root_information`).
    """

    def __init__(self, log, camera: Camera, frame_times: np.ndarray, exposure_time: float, pairs=()):
        self.log, self.frame_times, self.exposure, self.pairs = log, frame_times, exposure_time, list(pairs)
        self.h = camera.image_size[0]
        self.kinv = np.linalg.inv(camera.K)
        self.knots = np.linspace(0.0, self.h - 1.0, ROW_KNOTS)
        self.offsets = np.linspace(0.0, exposure_time, EXPOSURE_SAMPLES)
        w = np.full(EXPOSURE_SAMPLES, 1.0 / (EXPOSURE_SAMPLES - 1))
        w[[0, -1]] *= 0.5
        self.weights = w

    def with_pairs(self, pairs) -> "_FrameModel":
        out = object.__new__(_FrameModel)
        out.__dict__.update(self.__dict__, pairs=list(pairs))
        return out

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
        rot = Motion(self.log, camera, self.span(camera)).orientations(flat)
        return homography_matrices(camera.K, Trajectory(flat, rot), None).reshape(t.shape + (3, 3))

    def _at_rows(self, m: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(n, ...)``: the knots' values ``m`` ``(ROW_KNOTS, ...)`` interpolated linearly to rows ``v`` ``(n,)``."""
        a = np.clip(v, 0, self.h - 1) / max(self.h - 1, 1) * (ROW_KNOTS - 1)
        b0 = np.clip(np.floor(a).astype(int), 0, ROW_KNOTS - 2)
        f = (a - b0).reshape((-1,) + (1,) * (m.ndim - 1))
        return (1 - f) * m[b0] + f * m[b0 + 1]

    @staticmethod
    def _project(hs: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``(n, S, 2)``: ``proj(H_s x)`` for ``hs`` ``(n, S, 3, 3)``, ``x`` ``(n, 3)``."""
        q = np.einsum("nsij,nj->nsi", hs, x)
        return q[..., :2] / q[..., 2:3]

    def direction(self, hk: np.ndarray, uv: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """``(x (n, 3), path (n, S, 2))``: the scene directions whose blur centroid in the frame
        of ``hk`` (:meth:`homographies`' ``[k]``) is ``uv`` ``(n, 2)``, and their paths there.

        :data:`CENTROID_ITERATIONS` fixed-point steps from the inverse of the exposure's mean homography.
        """
        hs = self._at_rows(hk, uv[:, 1])
        mean = np.einsum("s,nsij->nij", self.weights, hs)
        q = uv.copy()
        for _ in range(CENTROID_ITERATIONS):
            x = np.linalg.solve(mean, np.c_[q, np.ones(len(q))][..., None])[..., 0]
            q = q + (uv - np.einsum("s,nsi->ni", self.weights, self._project(hs, x)))
        x = np.linalg.solve(mean, np.c_[q, np.ones(len(q))][..., None])[..., 0]
        return x, self._project(hs, x)

    def path(self, hk: np.ndarray, x: np.ndarray, rows: np.ndarray, iterations: int = 2) -> np.ndarray:
        """``(n, S, 2)``: the blur paths of directions ``x`` ``(n, 3)`` in the frame of ``hk``, the
        row (rolling shutter) iterated from ``rows`` ``(n,)``; ``iterations=0`` keeps ``rows``."""
        v = rows
        for _ in range(iterations):
            v = np.einsum("s,ns->n", self.weights, self._project(self._at_rows(hk, v), x)[..., 1])
        return self._project(self._at_rows(hk, v), x)

    def predictor(self, hs: np.ndarray, i: int, j: int, correction: Optional[Tuple[np.ndarray, float]] = None,
                  centre: Optional[np.ndarray] = None, scale: float = 1.0):
        """``predict(uv_i) -> (uv_j, path_i, path_j)`` for the matching (see
        :mod:`~torchdeblur.calibration.matching`), with an optional per-pair ``correction``
        ``(A, kappa)`` of :func:`~torchdeblur.calibration.matching.pair_correction`."""
        def predict(uv):
            x, pi = self.direction(hs[i], uv)
            pj = self.path(hs[j], x, uv[:, 1])
            cj = np.einsum("s,nsi->ni", self.weights, pj)
            if correction is not None:
                a, kappa = correction
                cj = cj + np.c_[(uv - centre) / scale, np.ones(len(uv))] @ a.T
                pi = pi.mean(1, keepdims=True) + (pi - pi.mean(1, keepdims=True)) * (1 + kappa)
                pj = pj.mean(1, keepdims=True) + (pj - pj.mean(1, keepdims=True)) * (1 + kappa)
            return cj, pi, pj
        return predict

    def predict(self, camera: Camera, hs: Optional[np.ndarray] = None) -> List[np.ndarray]:
        """Per pair, the predicted ``dst`` ``(n, 2)``: the centroid in frame ``j`` of the blur of the
        scene point whose centroid in frame ``i`` is ``src`` (frame ``j``'s rows at the measured ``dst``)."""
        hs = self.homographies(camera) if hs is None else hs
        out = []
        for (i, j, src, dst, *_) in self.pairs:
            x, _ = self.direction(hs[i], src)
            out.append(np.einsum("s,nsi->ni", self.weights, self.path(hs[j], x, dst[:, 1], iterations=0)))
        return out

    def residuals(self, camera: Camera, predicted: Optional[List[np.ndarray]] = None) -> np.ndarray:
        """``(2 n,)`` rotation-only residual: predicted minus matched ``dst`` of every pair, each
        ``L (p - d) sqrt(w)`` with the match's root information ``L`` and weight ``w``
        (``predicted``: :meth:`predict`'s, if made)."""
        predicted = self.predict(camera) if predicted is None else predicted
        return np.concatenate([(np.einsum("nij,nj->ni", q, p - d) * np.sqrt(w)[:, None]).ravel()
                               for p, (_, _, _, d, w, q) in zip(predicted, self.pairs)])

    def rays(self, camera: Camera) -> List[Tuple[np.ndarray, np.ndarray]]:
        """Per pair, the unit rays ``(n, 3)`` of ``src`` in frame ``i`` and of ``dst`` in frame ``j``,
        in the ``t0`` camera frame."""
        hs = self.homographies(camera)
        out = []
        for (i, j, src, dst, *_) in self.pairs:
            xa = self.direction(hs[i], src)[0] @ self.kinv.T
            xb = self.direction(hs[j], dst)[0] @ self.kinv.T
            out.append((xa / np.linalg.norm(xa, axis=1, keepdims=True), xb / np.linalg.norm(xb, axis=1, keepdims=True)))
        return out


class _Epipolar:
    """Parallax-free residual: each match's distance, pixels, to the epipolar plane of its pair.

    A static point seen from two camera centres lies on the plane through both rays and the
    baseline ``t``; with the rays ``x_a``, ``x_b`` (rotation from the gyro, :meth:`_FrameModel.rays`)
    the residual is ``f (x_a x x_b) . t / |x_a x t|``, the angle of ``x_b`` from that plane times
    the focal length. ``t`` (a direction) is solved per pair as the smallest eigenvector of the
    weighted scatter of ``x_a x x_b``, reweighted twice (:data:`EPIPOLAR_SOFT_PX`), its sign kept
    from the first evaluation so that finite differences stay smooth.

    Args:
        model: the :class:`_FrameModel` with the pairs.
        focal_px: focal length, pixels.
    """

    def __init__(self, model: _FrameModel, focal_px: float):
        self.model, self.f = model, float(focal_px)
        self.min_sin = np.sin(np.radians(EPIPOLE_MIN_DEG))
        self.reference: dict = {}
        self.directions: dict = {}

    def pair_residuals(self, camera: Camera) -> List[np.ndarray]:
        """Per pair, ``(n,)`` signed residuals, pixels (not weighted)."""
        out = []
        for n, ((xa, xb), (*_, w, _)) in enumerate(zip(self.model.rays(camera), self.model.pairs)):
            m = np.cross(xa, xb)
            wt = np.asarray(w, dtype=np.float64).copy()
            for _ in range(3):
                t = np.linalg.eigh((m * wt[:, None]).T @ m)[1][:, 0]
                ref = self.reference.setdefault(n, t.copy())
                t = -t if t @ ref < 0 else t
                den = np.maximum(np.linalg.norm(np.cross(xa, t), axis=1), self.min_sin)
                r = self.f * (m @ t) / den
                wt = w / den ** 2 / (1.0 + (r / EPIPOLAR_SOFT_PX) ** 2)
            self.directions[n] = t
            out.append(r)
        return out

    def residuals(self, camera: Camera) -> np.ndarray:
        """``(n,)`` all pairs' residuals times the square root of each match's weight."""
        return np.concatenate([r * np.sqrt(p[4]) for r, p in zip(self.pair_residuals(camera), self.model.pairs)])


__all__ = ["CENTROID_ITERATIONS", "EPIPOLAR_SOFT_PX", "EPIPOLE_MIN_DEG", "EXPOSURE_SAMPLES", "ROW_KNOTS"]
