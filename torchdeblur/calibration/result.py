"""What a calibration found: :class:`Calibration`, its summary, table and figure.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from ..motion.camera import Camera
from ..errors import TorchDeblurWarning
from ..motion.rotation import rotation_angle
from ..viz import save_figure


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
        residual_px: ``(before, after)`` rms residual of the fit, pixels, on the final matches:
            frames: each match's distance to its epipolar plane (``meta["residual"] ==
            "epipolar"``) or its prediction error (``"rotation"``; ``meta["prediction_px"]`` has
            that in both cases); poses: rotation error times the focal length.
        pairs: one dict per frame pair: ``i, j, matches`` (inliers), ``measured_px,
            predicted_before_px, predicted_after_px`` (median motion of the matches, the
            predictions rotation-only), ``residual_before_px, residual_after_px`` (rms of the
            fit's residual), ``prediction_before_px, prediction_after_px`` (rms prediction error;
            frames only), ``skipped`` (``None``, or why the pair was left out of the
            fit: then ``matches`` is the count it fell short with and the motions are NaN). With
            poses, one per window length ``j`` (in poses, ``i = 0``), ``matches`` = the number of
            windows, motions = rotation angle times the focal length, ``skipped`` = ``None``.
        scan: ``(offsets, cost)`` of the coarse time-offset scan, seconds: frames: ``1 -`` the mean
            cross-blurred correlation of the frames the gyro predicts; poses: ``1 -`` the
            correlation of the angular speeds (other values at their input).
        improved: whether the fit lowered the residual; if not, ``camera`` is ``initial``.
        source: ``"frames"`` or ``"poses"``.
        meta: how it was found: frames: ``residual`` (the one used) and ``residual_asked``,
            ``median_errors_px`` (of each fit ``"auto"`` made), ``frames_used``, ``skipped_pairs``,
            ``levels`` (block-mean factors of the two passes and the refinement), ``blur_px``,
            ``prediction_px`` (rms prediction error before, after), ``median_residual_px``,
            ``pass1_matches``, ``pass2_matches`` (per pair), ``first_fit`` (the camera after
            pass 1), ``frame_times_at``; poses: ``speed_correlation``, ``coarse_offset``,
            ``windows``; both: ``nfev``, ``status`` (of the least squares).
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
        kind = {"epipolar": " (distance to the epipolar planes)", "rotation": " (prediction error)"}.get(
            self.meta.get("residual"), "")
        lines = [f"residual: {self.residual_px[0]:.3f} px -> {self.residual_px[1]:.3f} px{kind}"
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
        a.set_ylabel("scan cost (other values at their input)")
        a.legend()
        idx = np.arange(len(self.pairs))
        b.plot(idx, [p["measured_px"] for p in self.pairs], "ko", label="measured")
        b.plot(idx, [p["predicted_before_px"] for p in self.pairs], "x", label="predicted, input camera")
        b.plot(idx, [p["predicted_after_px"] for p in self.pairs], "+", ms=10, label="predicted, fitted camera")
        b.set_xticks(idx, [f"{p['i']}-{p['j']}" for p in self.pairs], rotation=90 if len(idx) > 12 else 0)
        b.set_xlabel("pair")
        b.set_ylabel("median motion, px")
        b.legend()
        return save_figure(fig, path, dpi=100)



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


__all__ = ["Calibration"]
