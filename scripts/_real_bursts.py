"""Real-size synthetic bursts for the burst and consistency studies: 1080 x 1920 frames blurred by
real shake logs scaled up, rolling shutter, Poisson-Gaussian noise in linear light, sRGB, JPEG.

A burst is rendered from one sharp linear scene (a mosaic of scikit-image photos, so that little of
it is upscaled) with :func:`_bursts.render_burst` (the exact projective blur per 4-row band), then
given sensor noise in linear light, sRGB-encoded, quantised to 8 bits and JPEG-compressed. The
truth of a frame is the scene as its rows saw it at the start of their exposures (encoded).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import List, Optional

import numpy as np
import torch

from _bursts import _jpeg, render_burst
from _scenes import camera
from torchdeblur.calibration.exif import blur_extent
from torchdeblur.imu import ImuLog, read_imu
from torchdeblur.motion.camera import Camera
from torchdeblur.photo.color import linear_to_srgb, srgb_to_linear
from torchdeblur.photo.noise import poisson_gaussian_noise

SIZE = (1080, 1920)
FOCAL_PX = 1500.0
EXPOSURE = 0.02
READOUT = 0.025
FPS = 30.0
MARGIN = 200
PHOTONS, READ_SIGMA = 2000.0, 0.002
JPEG_QUALITY = 90
TILES = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "hubble_deep_field", "camera", "coins")


def mosaic(size, names=TILES) -> torch.Tensor:
    """``(1, 3, H, W)`` linear-light scene: 2 x 4 scikit-image photos, each resized to a tile (sRGB decoded)."""
    from skimage import data
    from skimage.transform import resize

    h, w = size
    rows, cols = 2, 4
    out = np.zeros((h, w, 3))
    for i, name in enumerate(names[: rows * cols]):
        img = getattr(data, name)()
        img = np.repeat(img[..., None], 3, axis=-1) if img.ndim == 2 else img[..., :3]
        r0, r1 = i // cols * h // rows, (i // cols + 1) * h // rows
        c0, c1 = i % cols * w // cols, (i % cols + 1) * w // cols
        out[r0:r1, c0:c1] = np.clip(resize(img, (r1 - r0, c1 - c0), order=3, anti_aliasing=True), 0, 1)
    return srgb_to_linear(torch.from_numpy(out).permute(2, 0, 1)[None].float())


@dataclass
class Burst:
    """A rendered burst: encoded frames ``(N, 3, H, W)``, the log and true camera, the frame times,
    and each frame's truth ``(N, 3, H, W)`` (encoded) where asked."""

    frames: torch.Tensor
    log: ImuLog
    camera: object
    times: np.ndarray
    exposure: float
    truth: Optional[torch.Tensor]
    blur_px: List[float]


def shake_window(path, start: float, duration: float, gain: float) -> ImuLog:
    """``duration`` seconds of the real shake log from ``start`` seconds into it, its rates times ``gain``."""
    full = read_imu(path)
    part = full.slice(full.time[0] + start, full.time[0] + start + duration)
    return ImuLog(time=part.time, gyro=part.gyro * gain)


def pan(log: ImuLog, rate) -> ImuLog:
    """``log`` with a steady rotation ``rate`` (rad/s, IMU axes) added: a pan."""
    return ImuLog(time=log.time, gyro=log.gyro + np.asarray(rate)[None])


def gain_for(log: ImuLog, cam, times, exposure: float, blur=(100.0, 250.0)) -> float:
    """The factor on the rates that puts the burst's median frame blur in the middle of ``blur`` px."""
    lengths = [blur_extent(log, cam, (t, t + exposure)) for t in times]
    return float(np.mean(blur) / max(np.median(lengths), 1e-6))


def study_motion(path, seed: int):
    """The burst study's motion for ``seed``: ``(shake, pan, t0, t_start, gain)``, the hand shake of a
    second of the log from ``t_start`` (seeded) with its rates scaled by ``gain`` so that 7 frames from
    ``t0`` have 100-250 px of blur (:func:`gain_for`), and the steady pan (6 rad/s about the vertical
    axis plus the same shake at a tenth)."""
    rng = np.random.default_rng(seed)
    t_start = float(rng.uniform(10.0, 150.0))
    base = shake_window(path, t_start, 1.0, 1.0)
    t0 = float(base.time[0]) + 0.2
    cam = Camera(focal_length_px=FOCAL_PX, image_size=SIZE, readout_time=READOUT)
    gain = gain_for(base, cam, t0 + np.arange(7) / FPS, EXPOSURE)
    shake = shake_window(path, t_start, 1.0, gain)
    panned = pan(shake_window(path, t_start, 1.0, 0.1 * gain), [0.0, 6.0, 0.0])
    return shake, panned, t0, t_start, gain


def render(log: ImuLog, count: int, *, start: float, seed: int = 0, scene: Optional[torch.Tensor] = None,
           truth_of: Optional[List[int]] = None, samples_per_px: float = 1.0, size=SIZE, focal_px: float = FOCAL_PX,
           margin: int = MARGIN, photons: float = PHOTONS, read_sigma: float = READ_SIGMA) -> Burst:
    """``count`` frames at :data:`FPS` from ``start`` (log time), noisy (``photons`` at white, read noise
    ``read_sigma``), sRGB, JPEG; truths of ``truth_of``."""
    cam = replace(camera(size, focal_px=focal_px), readout_time=READOUT)
    times = start + np.arange(count) / FPS
    scene = mosaic((size[0] + 2 * margin, size[1] + 2 * margin)) if scene is None else scene
    clean = render_burst(scene, log, cam, times, EXPOSURE, margin=margin, samples_per_pixel=samples_per_px,
                         dtype=torch.float32)
    g = torch.Generator().manual_seed(seed)
    frames = []
    for f in clean:
        noisy = poisson_gaussian_noise(f.clamp_min(0), photons, read_sigma, generator=g, clip=True)
        enc = np.round(linear_to_srgb(noisy).numpy() * 255).clip(0, 255).astype(np.uint8)
        frames.append(torch.from_numpy(_jpeg(enc, JPEG_QUALITY).astype(np.float32) / 255.0))
    truth = None
    if truth_of:
        truth = torch.zeros(count, *clean.shape[1:])
        for j in truth_of:
            truth[j] = linear_to_srgb(render_burst(scene, log, cam, [times[0], times[j]], 1e-6, margin=margin)[1].clamp(0, 1))
    blur = [blur_extent(log, cam, (t, t + EXPOSURE)) for t in times]
    return Burst(torch.stack(frames), log, cam, times, EXPOSURE, truth, blur)
