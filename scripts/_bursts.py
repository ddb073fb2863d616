"""Synthetic bursts for the calibration tests and study: blurred, noisy, JPEG-compressed frames.

Each frame is rendered with :func:`torchdeblur.projective_blur` from one sharp scene and the
camera's true motion (the IMU log read with the *true* time offset, readout and gyro scale), one
homography set per band of rows (rolling shutter). The scene is rendered on a canvas ``margin``
pixels larger on every side and cropped, so the borders show scene content, not a reflection.
"""

from __future__ import annotations

import io
from dataclasses import replace
from typing import Optional, Sequence

import numpy as np
import torch

from torchdeblur.blur import projective_blur
from torchdeblur.camera import Camera
from torchdeblur.motion import Motion

ROWS_PER_BAND = 4
"""Rows that share one exposure window in the rendering (a rolling shutter of 30 ms over 360 rows
moves 0.33 ms per band)."""
SAMPLES_PER_PIXEL = 3
"""Homographies per pixel of the longest path in an exposure."""


def render_burst(
    scene: torch.Tensor,
    log,
    camera: Camera,
    frame_times: Sequence[float],
    exposure_time: float,
    *,
    margin: int,
    noise_sigma: float = 0.0,
    jpeg_quality: Optional[int] = None,
    seed: int = 0,
) -> torch.Tensor:
    """Blurred frames ``(N, C, H, W)`` in [0, 1] of ``scene`` seen by ``camera`` moving as ``log`` says.

    Args:
        scene: ``(1, C, H + 2 margin, W + 2 margin)`` sharp image at the log time
            ``frame_times[0] + camera.time_offset`` (the pose every homography is relative to).
        log: :class:`~torchdeblur.imu.ImuLog`.
        camera: the true camera, ``image_size = (H, W)`` (its ``time_offset``, ``readout_time``,
            ``gyro_scale`` and ``cam_R_imu`` make the motion).
        frame_times: ``(N,)`` exposure starts of the first row, camera clock, seconds.
        exposure_time: seconds.
        margin: canvas pixels cropped on each side.
        noise_sigma: standard deviation of the Gaussian noise added before 8-bit quantisation.
        jpeg_quality: Pillow JPEG quality of a round trip; ``None`` = no compression.
        seed: of the noise.

    Returns:
        ``(N, C, H, W)`` float32 frames; quantised to 8 bits when ``noise_sigma`` or
        ``jpeg_quality`` is given.
    """
    h, w = camera.image_size
    hc, wc = h + 2 * margin, w + 2 * margin
    canvas = replace(camera, image_size=(hc, wc), principal_point=None)
    t = np.asarray(frame_times, dtype=np.float64) + camera.time_offset
    edges = np.unique(np.r_[np.arange(0, hc, ROWS_PER_BAND), hc])
    centres = 0.5 * (edges[:-1] + edges[1:] - 1) - margin
    delays = camera.row_delay(np.clip(centres, 0, h - 1))
    motion = Motion(log, canvas, (t[0], t[-1] + exposure_time + camera.readout_time))
    rate = float(np.abs(motion.angular_velocity(np.linspace(t[0], t[-1] + exposure_time, 200))).max())
    samples = max(2, int(np.ceil(SAMPLES_PER_PIXEL * rate * exposure_time * camera.focal_px * 1.5)) + 1)
    offsets = np.linspace(0.0, exposure_time, samples)
    k = canvas.K
    gen = np.random.default_rng(seed)
    frames = []
    for ti in t:
        times = (ti + delays[:, None] + offsets[None, :]).ravel()
        order = np.argsort(times, kind="stable")
        rot = np.empty((times.size, 3, 3))
        rot[order] = motion.trajectory(np.r_[t[0], times[order]]).rotations[1:]
        hom = k @ np.swapaxes(rot, -1, -2) @ np.linalg.inv(k)
        blurred = projective_blur(scene.to(torch.float64), torch.from_numpy(hom.reshape(len(delays), samples, 3, 3)),
                                  rows=edges)
        frame = blurred[0, :, margin:margin + h, margin:margin + w].numpy()
        if noise_sigma > 0 or jpeg_quality is not None:
            frame = np.clip(np.round((frame + noise_sigma * gen.standard_normal(frame.shape)) * 255), 0, 255).astype(np.uint8)
            if jpeg_quality is not None:
                frame = _jpeg(frame, jpeg_quality)
            frame = frame.astype(np.float64) / 255.0
        frames.append(torch.from_numpy(frame.astype(np.float32)))
    return torch.stack(frames)


def _jpeg(frame: np.ndarray, quality: int) -> np.ndarray:
    """A Pillow JPEG round trip of a ``(C, H, W)`` uint8 frame."""
    from PIL import Image

    img = Image.fromarray(frame[0] if frame.shape[0] == 1 else np.moveaxis(frame, 0, -1))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=quality)
    out = np.asarray(Image.open(io.BytesIO(buf.getvalue())))
    return out[None] if out.ndim == 2 else np.moveaxis(out, -1, 0)


def shake_log(path, start: float, duration: float):
    """``duration`` seconds of the shake log at ``path`` from ``start`` seconds into it (its own clock kept)."""
    from torchdeblur.imu import read_imu

    log = read_imu(path)
    return log.slice(log.time[0] + start, log.time[0] + start + duration)


def study_setup(argv, description: str, *, cases: int, seed: int, results: str, size) -> tuple:
    """The command line the calibration studies share (``--cases``, ``--seed``, ``--data`` the
    shared data folder, ``--out`` the results file ``scripts/results/<results>``), on one torch
    thread: ``(args, the whole phone_shake_gyro train log, the nominal camera of size ``size``:
    the iPhone 13 wide profile with identity cam_R_imu and unsmoothed gyro splines)``."""
    import argparse
    from pathlib import Path

    from torchdeblur.imu import read_imu

    root = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--cases", type=int, default=cases)
    parser.add_argument("--seed", type=int, default=seed)
    parser.add_argument("--data", type=Path, default=root.parent / "shared" / "data")
    parser.add_argument("--out", type=Path, default=root / "scripts" / "results" / results)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    full = read_imu(args.data / "phone_shake_gyro" / "gyro_train.txt")
    nominal = replace(Camera.from_profile("iphone13-wide", image_size=size), cam_R_imu=None, gyro_smoothing=0.0)
    return args, full, nominal


def burst_times(count: int, fps: float, start: float) -> np.ndarray:
    """``(count,)`` exposure starts ``1 / fps`` apart from ``start``."""
    return start + np.arange(count) / fps


__all__ = ["render_burst", "shake_log", "study_setup", "burst_times", "ROWS_PER_BAND"]
