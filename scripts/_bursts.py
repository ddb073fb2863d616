"""Synthetic bursts for the calibration tests and study: blurred, noisy, JPEG-compressed frames.

Each frame is rendered with :func:`torchdeblur.projective_blur` from one sharp scene and the
camera's true motion (the IMU log read with the *true* time offset, readout and gyro scale), one
homography set per band of rows (rolling shutter). The scene is rendered on a canvas ``margin``
pixels larger on every side and cropped, so the borders show scene content; beyond the canvas
the warps read its reflection, which is as static a scene as the canvas (frames that turn far
from the first see mirrored content at one side, and it matches like any other).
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
    samples_per_pixel: float = SAMPLES_PER_PIXEL,
    dtype: torch.dtype = torch.float64,
    window_only: bool = False,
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
        samples_per_pixel: homographies per pixel of the longest blur path (bilinear splats
            need about one; the default is generous for small frames).
        dtype: of the warps (``torch.float32`` halves the time of 1920 x 1080 frames).
        window_only: warp only the frame's own pixels out of the canvas (the same sum as
            ``projective_blur``: bilinear, reflected beyond the canvas, ``1 / S`` per homography),
            so that a wide ``margin`` costs nothing but the scene's size.

    Returns:
        ``(N, C, H, W)`` float32 frames; quantised to 8 bits when ``noise_sigma`` or
        ``jpeg_quality`` is given.
    """
    h, w = camera.image_size
    hc, wc = h + 2 * margin, w + 2 * margin
    canvas = replace(camera, image_size=(hc, wc), principal_point=None)
    t = np.asarray(frame_times, dtype=np.float64) + camera.time_offset
    edges = np.unique(np.r_[np.arange(0, h if window_only else hc, ROWS_PER_BAND), h if window_only else hc])
    centres = 0.5 * (edges[:-1] + edges[1:] - 1) - (0 if window_only else margin)
    delays = camera.row_delay(np.clip(centres, 0, h - 1))
    motion = Motion(log, canvas, (t[0], t[-1] + exposure_time + camera.readout_time))
    rate = float(np.abs(motion.angular_velocity(np.linspace(t[0], t[-1] + exposure_time, 200))).max())
    samples = max(2, int(np.ceil(samples_per_pixel * rate * exposure_time * camera.focal_px * 1.5)) + 1)
    offsets = np.linspace(0.0, exposure_time, samples)
    k = canvas.K
    gen = np.random.default_rng(seed)
    frames = []
    for ti in t:
        times = (ti + delays[:, None] + offsets[None, :]).ravel()
        order = np.argsort(times, kind="stable")
        rot = np.empty((times.size, 3, 3))
        rot[order] = motion.trajectory(np.r_[t[0], times[order]]).rotations[1:]
        hom = (k @ np.swapaxes(rot, -1, -2) @ np.linalg.inv(k)).reshape(len(delays), samples, 3, 3)
        if window_only:
            frame = _window_blur(scene.to(dtype), hom, edges, margin, (h, w)).to(torch.float64)[0].numpy()
        else:
            blurred = projective_blur(scene.to(dtype), torch.from_numpy(hom), rows=edges).to(torch.float64)
            frame = blurred[0, :, margin:margin + h, margin:margin + w].numpy()
        if noise_sigma > 0 or jpeg_quality is not None:
            frame = np.clip(np.round((frame + noise_sigma * gen.standard_normal(frame.shape)) * 255), 0, 255).astype(np.uint8)
            if jpeg_quality is not None:
                frame = _jpeg(frame, jpeg_quality)
            frame = frame.astype(np.float64) / 255.0
        frames.append(torch.from_numpy(frame.astype(np.float32)))
    return torch.stack(frames)


def _window_blur(scene: torch.Tensor, hom: np.ndarray, edges: np.ndarray, margin: int, size, chunk: int = 32) -> torch.Tensor:
    """``(1, C, H, W)``: ``projective_blur`` of the canvas ``scene`` ``(1, C, H + 2 m, W + 2 m)`` by the
    canvas homographies ``hom`` ``(R, S, 3, 3)`` (band ``r`` = frame rows ``edges[r] .. edges[r + 1]``),
    computed at the frame's pixels only (canvas pixel = frame pixel + ``margin``)."""
    import torch.nn.functional as F

    h, w = size
    _, c, hc, wc = scene.shape
    inv = torch.from_numpy(np.linalg.inv(hom))  # canvas pixels at t -> canvas pixels at t0, float64
    out = torch.zeros(1, c, h, w, dtype=scene.dtype)
    u = torch.arange(w, dtype=torch.float64) + margin
    for r, (r0, r1) in enumerate(zip(edges[:-1], edges[1:])):
        v = torch.arange(r0, r1, dtype=torch.float64) + margin
        pts = torch.stack(torch.broadcast_tensors(u[None, :], v[:, None], torch.ones(1, 1, dtype=torch.float64)), -1)
        acc = torch.zeros(1, c, r1 - r0, w, dtype=scene.dtype)
        for s0 in range(0, inv.shape[1], chunk):
            q = torch.einsum("sij,hwj->shwi", inv[r, s0:s0 + chunk], pts)
            xy = q[..., :2] / q[..., 2:3]
            grid = torch.stack([2 * xy[..., 0] / (wc - 1) - 1, 2 * xy[..., 1] / (hc - 1) - 1], -1).to(scene.dtype)
            n = grid.shape[0]
            warped = F.grid_sample(scene, grid.reshape(1, n * (r1 - r0), w, 2), mode="bilinear", padding_mode="reflection",
                                   align_corners=True)
            acc += warped.reshape(1, c, n, r1 - r0, w).sum(2)
        out[:, :, r0:r1] = acc / inv.shape[1]
    return out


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


def shaken_burst(size, times, exposure_time: float, *, focal_px: float, readout_time: float, rms, seed: int,
                 noise_sigma: float, margin: int = 40) -> tuple:
    """A small test burst: scikit-image's astronaut blurred by synthetic hand shake
    (:func:`torchdeblur.data.hand_shake`, 1.5 s at 200 Hz, ``rms`` rad/s per axis, ``seed``), noise
    and JPEG 90. Returns ``(log, camera, frames (N, 3, H, W), truth of frame 1 (3, H, W))``."""
    from _scenes import camera, photo
    from torchdeblur.data import hand_shake

    log = hand_shake(duration=1.5, rate=200, rms=rms, seed=seed)
    cam = replace(camera(size, focal_px=focal_px), readout_time=readout_time)
    scene = photo((size[0] + 2 * margin, size[1] + 2 * margin), "astronaut").float()
    frames = render_burst(scene, log, cam, times, exposure_time, margin=margin, noise_sigma=noise_sigma, jpeg_quality=90,
                          seed=0)
    truth = render_burst(scene, log, cam, [times[0], times[1]], 1e-6, margin=margin)[1]
    return log, cam, frames, truth


__all__ = ["render_burst", "shake_log", "shaken_burst", "study_setup", "burst_times", "ROWS_PER_BAND"]
