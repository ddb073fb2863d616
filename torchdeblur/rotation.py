"""Small SO(3) helpers in float64 NumPy: hat, exponential and log maps, cumulative products.

Convention:
    Rotation vectors ``phi`` (..., 3) in radians, axis times angle; ``rotvec_to_matrix(phi)`` is
    ``exp([phi]x)``. Matrices act on column vectors.
"""

from __future__ import annotations

import numpy as np


def hat(v: np.ndarray) -> np.ndarray:
    """``[v]x``: the ``(..., 3, 3)`` skew matrix with ``hat(a) @ b = cross(a, b)``."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def rotvec_to_matrix(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula, ``(..., 3) -> (..., 3, 3)``, accurate down to zero angle.

    Example:
        >>> r = rotvec_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
        >>> np.round(r @ [1.0, 0.0, 0.0], 12) + 0.0
        array([0., 1., 0.])
    """
    phi = np.asarray(phi, dtype=np.float64)
    theta2 = np.sum(phi * phi, axis=-1)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    safe = np.where(small, 1.0, theta)
    # Taylor series below 1e-4 rad keep both coefficients exact to float64 precision.
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = hat(phi)
    return np.eye(3) + a * k + b * (k @ k)


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotvec_to_matrix` for angles in ``[0, pi)``, ``(..., 3, 3) -> (..., 3)``."""
    r = np.asarray(r, dtype=np.float64)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)[..., None]
    vee = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    sin = np.sin(theta)
    scale = np.where(theta < 1e-6, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(theta < 1e-6, 1.0, sin)))
    return vee * scale


def rotation_angle(r: np.ndarray) -> np.ndarray:
    """Angle of each rotation, radians, ``(..., 3, 3) -> (...)``; robust near 0 and pi."""
    r = np.asarray(r, dtype=np.float64)
    vee = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    return np.arctan2(np.linalg.norm(vee, axis=-1) / 2.0, (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0)


def cumulative_product(steps: np.ndarray) -> np.ndarray:
    """``out[i] = steps[0] @ steps[1] @ ... @ steps[i]`` for ``(N, 3, 3)``, by parallel prefix.

    ``ceil(log2 N)`` batched passes instead of ``N`` sequential products.
    """
    out = np.array(steps, dtype=np.float64, copy=True)
    shift = 1
    while shift < len(out):
        out[shift:] = out[:-shift] @ out[shift:]
        shift *= 2
    return out


def project_to_so3(r: np.ndarray) -> np.ndarray:
    """The nearest rotation (polar decomposition by SVD), ``(..., 3, 3)``."""
    u, _, vt = np.linalg.svd(r)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, -1] *= d[..., None]
    return u @ vt
