"""Small SO(3) helpers in float64 NumPy: hat, exponential and log maps, cumulative products.

The exponential map is SciPy's (``scipy.spatial.transform.Rotation``); the log map and the
angle stay here because they are measured faster at the same accuracy, and SciPy has no hat
operator and no cumulative product.

Convention:
    Rotation vectors ``phi`` (..., 3) in radians, axis times angle; ``rotvec_to_matrix(phi)`` is
    ``exp([phi]x)``. Matrices act on column vectors.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

SMALL_ANGLE = 1e-6
"""rad: below it ``theta / (2 sin theta)`` is ``1/2 + theta^2 / 12`` to float64 precision (the next
term, ``7 theta^4 / 720``, is under 1e-23)."""


def hat(v: np.ndarray) -> np.ndarray:
    """``[v]x``: the ``(..., 3, 3)`` skew matrix with ``hat(a) @ b = cross(a, b)``."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def rotvec_to_matrix(phi: np.ndarray) -> np.ndarray:
    """``exp([phi]x)``, ``(..., 3) -> (..., 3, 3)``: SciPy's ``Rotation.from_rotvec``.

    Measured against the Rodrigues formula this module had: the same matrices to 2.2e-16, and
    10x faster at 10,000 rotations (0.67 ms against 6.1 ms).

    Example:
        >>> r = rotvec_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
        >>> np.round(r @ [1.0, 0.0, 0.0], 12) + 0.0
        array([0., 1., 0.])
    """
    phi = np.asarray(phi, dtype=np.float64)
    flat = phi.reshape(-1, 3)
    if flat.shape[0] == 0:  # older SciPy refuses an empty stack
        return np.zeros(phi.shape[:-1] + (3, 3))
    return Rotation.from_rotvec(flat).as_matrix().reshape(phi.shape[:-1] + (3, 3))


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotvec_to_matrix` for angles in ``[0, pi)``, ``(..., 3, 3) -> (..., 3)``.

    Kept rather than SciPy's ``Rotation.from_matrix(r).as_rotvec()``: measured 19x faster at
    10,000 rotations (0.97 ms against 18 ms) and as accurate (round trips to 1.3e-16 relative
    from 1e-9 rad to 1 rad); within 1e-6 rad of pi it loses digits (3.6e-5 relative), where
    SciPy's quaternion route does not.
    """
    r = np.asarray(r, dtype=np.float64)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)[..., None]
    vee = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    sin = np.sin(theta)
    small = theta < SMALL_ANGLE
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    return vee * scale


def rotation_angle(r: np.ndarray) -> np.ndarray:
    """Angle of each rotation, radians, ``(..., 3, 3) -> (...)``; robust near 0 and pi.

    Kept rather than SciPy's ``Rotation.from_matrix(r).magnitude()``: the same angles (to
    1.3e-16 relative) 10x faster at 10,000 rotations (1.0 ms against 10 ms).
    """
    r = np.asarray(r, dtype=np.float64)
    vee = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    return np.arctan2(np.linalg.norm(vee, axis=-1) / 2.0, (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0)


def cumulative_product(steps: np.ndarray) -> np.ndarray:
    """``out[i] = steps[0] @ steps[1] @ ... @ steps[i]`` for ``(N, 3, 3)``, by parallel prefix.

    ``ceil(log2 N)`` batched passes instead of ``N`` sequential products (SciPy's ``Rotation``
    has no cumulative product).
    """
    out = np.array(steps, dtype=np.float64, copy=True)
    shift = 1
    while shift < len(out):
        out[shift:] = out[:-shift] @ out[shift:]
        shift *= 2
    return out

