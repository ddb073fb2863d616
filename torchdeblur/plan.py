"""What a scene needs: decide before any work, and say what was left out and why.

Every decision carries its estimated error (pixels of PSF displacement left unmodelled) and
the work it saves. DESIGN section 7.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np
import torch

from ._check import as_float64_array, check_positive
from .errors import InputValueError
from .field import cell_centres
from .motion import Motion, homography_matrices
from .psf import _sample_times, displacements

DEFAULT_GRIDS: Tuple[Tuple[int, int], ...] = ((1, 1), (2, 2), (3, 4), (6, 8), (12, 16), (24, 32))


@dataclass(frozen=True)
class Decision:
    """One choice of the plan.

    Attributes:
        name: what was decided (``"translation"``, ``"grid"``, ...).
        choice: the value chosen.
        reason: why, in words, with the numbers.
        error_px: estimated PSF displacement error the choice leaves, pixels (0 = exact).
        saved: the work it saves, in words.
    """

    name: str
    choice: object
    reason: str
    error_px: float = 0.0
    saved: str = ""


@dataclass(frozen=True)
class Plan:
    """The decisions for one photo: what to compute and what to leave out.

    Attributes:
        translation: model camera translation (read the accelerometer).
        distance: scene distance to use, metres, or ``None`` (rotation only).
        grid: ``(gh, gw)`` of the PSF field; ``(1, 1)`` = one PSF for the whole image.
        deconvolve: whether the blur is large enough to deconvolve.
        rolling_shutter: whether rows get their own exposure windows.
        gravity: ``"channel"``, ``"estimated"`` or ``"unused"``.
        blur_px: largest displacement of any image point during the exposure, pixels.
        decisions: the list of :class:`Decision` with reasons and error estimates.
        seconds: time spent planning.
    """

    translation: bool
    distance: Optional[float]
    grid: Tuple[int, int]
    deconvolve: bool
    rolling_shutter: bool
    gravity: str
    blur_px: float
    decisions: List[Decision] = field(default_factory=list)
    seconds: float = 0.0

    def __str__(self) -> str:
        lines = [f"plan ({self.seconds * 1e3:.1f} ms): largest blur {self.blur_px:.2f} px"]
        width = max(len(d.name) for d in self.decisions) if self.decisions else 0
        for d in self.decisions:
            extra = f"; est. error {d.error_px:.3g} px" if d.error_px else ""
            saved = f"; saves {d.saved}" if d.saved else ""
            lines.append(f"  {d.name:<{width}}  {d.choice!s:<10} {d.reason}{extra}{saved}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """A JSON-friendly summary."""
        return {
            "translation": self.translation,
            "distance": self.distance,
            "grid": list(self.grid),
            "deconvolve": self.deconvolve,
            "rolling_shutter": self.rolling_shutter,
            "gravity": self.gravity,
            "blur_px": self.blur_px,
            "decisions": [
                {"name": d.name, "choice": d.choice if isinstance(d.choice, (bool, int, float, str)) else str(d.choice),
                 "reason": d.reason, "error_px": d.error_px, "saved": d.saved}
                for d in self.decisions
            ],
        }


def _probe_points(image_size: Tuple[int, int], n: int = 9) -> torch.Tensor:
    """``(n, n, 2)`` points over the whole image including its corners, ``(u, v)``."""
    h, w = image_size
    u = torch.linspace(0.0, w - 1.0, n, dtype=torch.float64)
    v = torch.linspace(0.0, h - 1.0, n, dtype=torch.float64)
    vv, uu = torch.meshgrid(v, u, indexing="ij")
    return torch.stack([uu, vv], -1)


def _interpolate_cells(cells: torch.Tensor, points: torch.Tensor, image_size: Tuple[int, int]) -> torch.Tensor:
    """Bilinear interpolation of per-cell paths ``(gh, gw, S, 2)`` at ``points`` ``(N, 2)``.

    The hat windows of a partition of unity centred on the cell centres, flat beyond the outer
    centres: the forward model's approximation of the field between cells.
    """
    gh, gw = cells.shape[:2]
    h, w = image_size
    fj = ((points[:, 0] + 0.5) * gw / w - 0.5).clamp(0, gw - 1)
    fi = ((points[:, 1] + 0.5) * gh / h - 0.5).clamp(0, gh - 1)
    j0 = fj.floor().long().clamp(max=max(gw - 2, 0))
    i0 = fi.floor().long().clamp(max=max(gh - 2, 0))
    j1 = (j0 + 1).clamp(max=gw - 1)
    i1 = (i0 + 1).clamp(max=gh - 1)
    a = (fj - j0)[:, None, None]
    b = (fi - i0)[:, None, None]
    return (
        (1 - a) * (1 - b) * cells[i0, j0] + a * (1 - b) * cells[i0, j1] + (1 - a) * b * cells[i1, j0] + a * b * cells[i1, j1]
    )


def make_plan(
    log,
    camera,
    exposure: Tuple[float, float],
    distance: Optional[float] = None,
    *,
    translation_threshold: float = 0.1,
    field_tolerance: float = 0.5,
    blur_threshold: float = 0.5,
    grids: Sequence[Tuple[int, int]] = DEFAULT_GRIDS,
    samples: int = 64,
) -> Plan:
    """Decide what a photo needs before any work is done (DESIGN section 7).

    * **translation**: with a scene distance and an accelerometer, the camera translation is
      integrated once and dropped where it moves the image by less than
      ``translation_threshold`` pixels (the accelerometer path is then not used again); without
      a distance or an accelerometer it is never computed.
    * **grid**: the coarsest of ``grids`` whose bilinear interpolation of the cell-centre paths
      (the forward model's blend, flat beyond the outer centres) reproduces the paths of a
      9 x 9 probe of the image (corners included) within ``field_tolerance`` pixels RMS over
      the probe and the exposure (the worst point is reported too: it sits at the image's
      corners, where the outer cells' PSFs are extended); ``(1, 1)`` (one PSF) where the field
      varies less than that.
    * **deconvolve**: skipped where no image point moves by ``blur_threshold`` pixels or more.
    * **rolling shutter** and **gravity**: used only where the inputs have them.

    Args:
        log: :class:`~torchdeblur.imu.ImuLog`.
        camera: :class:`~torchdeblur.camera.Camera`.
        exposure: ``(t_start, t_end)`` camera time, seconds.
        distance: scene distance, metres; ``None`` = far.
        translation_threshold, field_tolerance, blur_threshold: pixels.
        grids: candidate ``(gh, gw)``, coarsest first.
        samples: path samples per probe point (the plan's estimates, not the PSF's).

    Returns:
        :class:`Plan`.

    Raises:
        ExposureError: the log does not cover the exposure.
    """
    start = time.perf_counter()
    window = as_float64_array(exposure, "exposure", ndim=1)
    if window.shape != (2,) or window[1] < window[0]:
        raise InputValueError(f"`exposure` must be (t_start, t_end) with t_end >= t_start, got {exposure!r}")
    ts, te = float(window[0]), float(window[1])
    for name, value in (("translation_threshold", translation_threshold), ("field_tolerance", field_tolerance), ("blur_threshold", blur_threshold)):
        check_positive(value, name)
    if distance is not None:
        distance = check_positive(distance, "distance", finite=False)
        distance = None if math.isinf(distance) else distance
    if not grids:
        raise InputValueError("`grids` must name at least one (gh, gw) candidate")
    decisions: List[Decision] = []
    h, w = camera.image_size
    rolling = camera.readout_time > 0
    probe = _probe_points((h, w))
    offset = camera.time_offset
    max_delay = float(camera.row_delay(h - 1))
    wants_translation = distance is not None and log.accel is not None
    motion = Motion(log, camera, (ts + offset, te + offset + max_delay), translation=wants_translation)
    K = camera.K

    def paths(points: torch.Tensor, translation: bool) -> torch.Tensor:
        """``(..., S, 2)`` paths of ``points`` ``(..., 2)``, each row of points with its own window."""
        flat = points.reshape(-1, 2)
        delays = camera.row_delay(flat[:, 1].numpy())
        out = torch.empty(flat.shape[0], samples, 2, dtype=torch.float64)
        for delay in np.unique(delays):
            t, _ = _sample_times(ts + offset + delay, te + offset + delay, samples)
            traj = motion.trajectory(t, translation=translation)
            hs = torch.from_numpy(homography_matrices(K, traj, distance if translation else None))
            sel = torch.from_numpy(delays == delay)
            out[sel] = displacements(hs, flat[sel])
        return out.reshape(*points.shape[:-1], samples, 2)

    rotation_paths = paths(probe, translation=False)
    use_translation = False
    if distance is None:
        decisions.append(Decision("translation", False, "no scene distance given: far scene, rotation only", saved="the accelerometer is not read"))
    elif log.accel is None:
        decisions.append(Decision("translation", False, "the log has no accelerometer", saved="no translation work"))
    else:
        full = paths(probe, translation=True)
        shift = float((full - rotation_paths).norm(dim=-1).max())
        use_translation = shift >= translation_threshold
        reason = f"translation moves the image by {shift:.3g} px at {distance:g} m (threshold {translation_threshold:g} px)"
        decisions.append(
            Decision("translation", use_translation, reason, error_px=0.0 if use_translation else shift,
                     saved="" if use_translation else "the accelerometer path in every PSF")
        )
    probe_paths = paths(probe, translation=True) if use_translation else rotation_paths
    blur = float(probe_paths.norm(dim=-1).max())

    deconvolve = blur >= blur_threshold
    decisions.append(
        Decision("deconvolve", deconvolve, f"largest blur {blur:.3g} px (threshold {blur_threshold:g} px)",
                 error_px=0.0 if deconvolve else blur, saved="" if deconvolve else "all deconvolution: the input is returned")
    )

    flat_probe = probe.reshape(-1, 2)
    flat_paths = probe_paths.reshape(-1, samples, 2)
    grid, grid_error = tuple(grids[-1]), math.inf
    worst = math.inf
    for candidate in grids:
        cells = paths(cell_centres((h, w), tuple(candidate)), translation=use_translation)
        miss = (_interpolate_cells(cells, flat_probe, (h, w)) - flat_paths).norm(dim=-1)
        grid, grid_error, worst = tuple(candidate), float(miss.pow(2).mean().sqrt()), float(miss.max())
        if grid_error <= field_tolerance:
            break
    cells = grid[0] * grid[1]
    densest = max(g[0] * g[1] for g in grids)
    if grid == (1, 1) and grid_error <= field_tolerance:
        reason = f"one PSF: the field varies by {grid_error:.3g} px RMS ({worst:.3g} px at worst) across the image"
    elif grid_error <= field_tolerance:
        reason = f"coarsest grid whose paths stay within {field_tolerance:g} px RMS of the exact ones ({worst:.3g} px at worst)"
    else:
        reason = f"no candidate reaches {field_tolerance:g} px RMS; the densest is used ({worst:.3g} px at worst)"
    decisions.append(Decision("grid", f"{grid[0]}x{grid[1]}", reason, error_px=grid_error,
                              saved=f"{densest // cells}x fewer regions than {densest} cells" if cells < densest else ""))
    decisions.append(
        Decision("rolling shutter", rolling,
                 f"readout {camera.readout_time * 1e3:.3g} ms: each row of cells gets its own window" if rolling else "global shutter (readout_time = 0)",
                 saved="" if rolling else "per-row windows")
    )
    if not use_translation:
        gravity = "unused"
        decisions.append(Decision("gravity", gravity, "no translation: gravity is not needed", saved="gravity removal"))
    elif log.gravity is not None:
        gravity = "channel"
        decisions.append(Decision("gravity", gravity, "removed with the log's gravity channel (a - 9.80665 g)"))
    else:
        gravity = "estimated"
        decisions.append(Decision("gravity", gravity, "no gravity channel: taken as the window mean of the rotated acceleration"))
    return Plan(
        translation=use_translation,
        distance=distance if use_translation else None,
        grid=grid,
        deconvolve=deconvolve,
        rolling_shutter=rolling,
        gravity=gravity,
        blur_px=blur,
        decisions=decisions,
        seconds=time.perf_counter() - start,
    )
