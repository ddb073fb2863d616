"""One timeline from several: gaps, the span every stream covers, repairs of unsorted or duplicated samples.

What :class:`~torchdeblur.imu.log.ImuLog` and the readers share: :func:`gap_intervals` (the
intervals longer than a multiple of the median), :func:`align_streams` (other sensors put on the
gyroscope's timeline, never bridging a gap) and :func:`repair_index` / :func:`repair_message`
(sorting, dropping duplicates and non-finite rows, and saying so).
"""

from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import numpy as np

from .._check import format_time
from ..errors import InputValueError


def gap_intervals(t: np.ndarray, factor: float) -> np.ndarray:
    """``(G, 2)`` array of ``(t[i], t[i + 1])`` where ``t[i + 1] - t[i] > factor * median dt``."""
    if t.size < 2:
        return np.empty((0, 2))
    with np.errstate(over="ignore", invalid="ignore"):
        dt = np.diff(t)
        idx = np.flatnonzero(dt > factor * np.median(dt))
    return np.stack([t[idx], t[idx + 1]], axis=1)



def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``fp`` (M, 3) from ``xp`` (M,) to ``x`` (N,)."""
    if xp.shape == x.shape and np.array_equal(xp, x):
        return fp.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        return np.stack([np.interp(x, xp, fp[:, j]) for j in range(fp.shape[1])], axis=1)



def repair_index(t: np.ndarray, arrays: List[np.ndarray]) -> Tuple[np.ndarray, Dict[str, int]]:
    """Indices that sort ``t`` (``(N,)``), drop non-finite rows (of ``t`` or any ``(N, 3)`` array)
    and duplicated timestamps (the first one kept), and the counts of each."""
    finite = np.isfinite(t)
    for a in arrays:
        finite &= np.isfinite(a).all(axis=1)
    idx = np.flatnonzero(finite)
    tt = t[idx]
    unsorted = int(np.sum(np.diff(tt) < 0)) if tt.size > 1 else 0
    order = np.argsort(tt, kind="stable")
    idx, tt = idx[order], tt[order]
    dup = np.zeros(tt.size, dtype=bool)
    if tt.size > 1:
        dup[1:] = np.diff(tt) == 0
    idx = idx[~dup]
    counts = {"nonfinite": int(t.size - finite.sum()), "unsorted": unsorted, "duplicates": int(dup.sum()),
              "kept": int(idx.size), "total": int(t.size)}
    return idx, counts



def repair_message(where: str, c: Dict[str, int]) -> Optional[str]:
    """The warning text for :func:`repair_index`'s counts ``c``; ``None`` where nothing was repaired."""
    if not (c["nonfinite"] or c["unsorted"] or c["duplicates"]):
        return None
    return (f"{where}: dropped {c['nonfinite']} row(s) with NaN/Inf, sorted {c['unsorted']} out-of-order "
            f"timestamp(s), dropped {c['duplicates']} duplicated timestamp(s) (the first of each kept); "
            f"{c['kept']} of {c['total']} samples remain")



def align_streams(t_g: np.ndarray, w: np.ndarray, others: Dict[str, Tuple[np.ndarray, np.ndarray]], gap_factor: float):
    """Put the ``others`` streams on the gyro timeline; see :meth:`ImuLog.from_streams`.

    Args:
        t_g, w: ``(M,)`` gyro times and ``(M, 3)`` values, checked.
        others: name -> ``(K,)`` times and ``(K, 3)`` values, checked, on the same clock.
        gap_factor: > 1, see :meth:`ImuLog.gaps`.

    Returns:
        ``(t, w, values, info)``: the kept ``(N,)`` gyro times and ``(N, 3)`` rates, each other
        stream interpolated to ``(N, 3)``, and what was cropped or dropped.
    """
    spans = {"gyro": (t_g[0], t_g[-1])}
    spans.update({k: (t[0], t[-1]) for k, (t, _) in others.items()})
    lo = max(a for a, _ in spans.values())
    hi = min(b for _, b in spans.values())
    listing = ", ".join(f"`{k}` spans [{format_time(a)}, {format_time(b)}] s" for k, (a, b) in spans.items())
    if lo > hi:
        raise InputValueError(f"the streams do not overlap in time: {listing}; are they on one clock?")
    keep = (t_g >= lo) & (t_g <= hi)
    cropped = int(t_g.size - keep.sum())
    in_gaps = np.zeros_like(keep)
    for t, _ in others.values():
        for a, b in gap_intervals(t, gap_factor):
            in_gaps |= (t_g > a) & (t_g < b)
    dropped = int((keep & in_gaps).sum())
    keep &= ~in_gaps
    if not keep.any():
        raise InputValueError(
            f"no `gyro` sample lies in the span [{format_time(lo)}, {format_time(hi)}] s that all streams cover ({listing})")
    t = t_g[keep]
    values = {k: _interp_rows(t, tk, vk) for k, (tk, vk) in others.items()}
    sizes = {"gyro": t_g.size, **{k: tk.size for k, (tk, _) in others.items()}}
    info = {"cropped": cropped, "dropped_in_gaps": dropped,
            "streams": {k: {"samples": int(sizes[k]), "span": (float(a), float(b))} for k, (a, b) in spans.items()}}
    return t, w[keep], values, info


__all__ = ["align_streams", "gap_intervals", "repair_index", "repair_message"]
