"""Long-blur photo scenes (issue 32): a real photo, real shake, rolling shutter, lamps, phone noise, JPEG.

Shared by ``scripts/long_blur_study.py``, ``scripts/plan_long_blur.py`` and the 12 MP command-line
check. Each scene is built once and cached in the git-ignored ``results/cache/``.

- **Sharp image**: frame 8 of ``../shared/data/realshake_iphone_billiards`` (1920 x 1440, one of
  its sharp frames: a few px of blur of its own), linearised (sRGB, IEC 61966-2-1), six lamps
  painted in at 2-20 x white. At 1080 x 1920 its rows 180-1259, the rows above and below kept as
  real image for the blur to bring in; at 12 MP (3024 x 4032) the whole frame upscaled 2.1 x
  (bicubic): softer than a phone's 12 MP at the pixel, the motion is what is under test.
- **Motion**: ``../shared/data/phone_shake_gyro/gyro_train.txt`` (a real hand-shaken phone, 210 Hz),
  a 60 ms exposure from ``start`` seconds into the log, the rates scaled by ``scale``; the
  camera of the frame (f = 1441.35 px at 1920 x 1440, 3026.8 px at 12 MP), a 30 ms
  rolling-shutter readout.
- **Blur**: the library's forward model (:class:`~torchdeblur.forward.engine.FieldOperator`) of a
  dense 24 x 32 field of that log, so the deconvolvers' field (a coarser grid of the same log) is
  the exact model up to its grid: the case where iterating longer pays (the prototype's ``eff``
  scene; with the exact projective render the forward model's own 38.5 dB error stops
  Richardson-Lucy near 20 iterations, issue 32 side finding 1).
- **Sensor**: Poisson-Gaussian noise (ISO 200: 2000 e- at white, read noise 0.0015), clipped at
  white, sRGB-encoded, 8 bit, Pillow JPEG at quality 90.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Tuple

import numpy as np
import torch

import torchdeblur as td
from torchdeblur.color import linear_to_srgb, srgb_to_linear
from torchdeblur.imu import ImuLog
from torchdeblur.noise import poisson_gaussian_noise

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
FRAME = DATA / "realshake_iphone_billiards" / "rgb" / "000008.jpg"
GYRO = DATA / "phone_shake_gyro" / "gyro_train.txt"
CACHE = ROOT / "results" / "cache"
FRAME_SIZE = (1440, 1920)
FOCAL_FRAME = 1441.35
"""The frame's focal length at 1920 x 1440, px (``camera_matrix.csv``)."""
READOUT = 0.030
EXPOSURE_LEN = 0.060
LAMPS = [((200, 300), 6, 2.0), ((150, 1250), 5, 4.0), ((600, 800), 8, 8.0), ((900, 420), 9, 12.0),
         ((820, 1500), 6, 16.0), ((420, 1700), 5, 20.0)]
"""``((row, col) in the 1080 x 1920 crop, radius px, brightness x white)``."""
ISO = {"ISO 200": (2000.0, 0.0015), "ISO 1600": (250.0, 0.004)}
RENDER_GRID = (24, 32)


@dataclass(frozen=True)
class SceneSpec:
    """One long-blur scene: its size, the log window ``start`` (s into the gyro log) and the rates' ``scale``."""

    name: str
    size: Tuple[int, int]
    start: float
    scale: float
    iso: str = "ISO 200"
    quality: int = 90


SCENES = {
    "1080p-long": SceneSpec("1080p-long", (1080, 1920), 6.22, 1.25),
    "1080p-medium": SceneSpec("1080p-medium", (1080, 1920), 6.22, 0.75),
    "12mp-long": SceneSpec("12mp-long", (3024, 4032), 6.22, 0.75),
}
"""The study's scenes: 1080p with about 200 and 120 px of largest displacement, 12 MP with about 250."""


def shake_log(start: float, scale: float) -> ImuLog:
    """The real shake from ``start`` s into the gyro log, rates x ``scale``; time 0 is ``start - 0.1``."""
    log = td.read_imu(GYRO)
    t = log.time - log.time[0]
    keep = (t >= start - 0.1) & (t <= start + EXPOSURE_LEN + READOUT + 0.1)
    return ImuLog(time=t[keep] - (start - 0.1), gyro=log.gyro[keep] * scale)


EXPOSURE = (0.1, 0.1 + EXPOSURE_LEN)


def camera(size: Tuple[int, int], readout: float = READOUT) -> td.Camera:
    """The frame's camera at ``size`` (1080 x 1920: the crop, its own centre; 12 MP: the frame upscaled 2.1 x)."""
    focal = FOCAL_FRAME * (size[1] / FRAME_SIZE[1])
    return td.Camera(focal_length_mm=focal * 0.0017, pixel_size_mm=0.0017, image_size=size, readout_time=readout)


def sharp_canvas(size: Tuple[int, int]) -> Tuple[torch.Tensor, int]:
    """``(canvas (1, 3, Hc, W) linear float64, top)``: the sharp scene with its lamps, the photo its rows
    ``top .. top + H``."""
    from PIL import Image

    img = Image.open(FRAME).convert("RGB")
    factor = size[1] / FRAME_SIZE[1]
    if factor != 1:
        img = img.resize((size[1], round(FRAME_SIZE[0] * factor)), Image.BICUBIC)
    arr = np.asarray(img, dtype=np.float32) / 255.0
    lin = srgb_to_linear(torch.from_numpy(arr).permute(2, 0, 1)[None].double()).clamp(0, 1)
    top = (lin.shape[-2] - size[0]) // 2
    rows, cols = torch.meshgrid(torch.arange(lin.shape[-2]), torch.arange(lin.shape[-1]), indexing="ij")
    scale = size[1] / 1920
    for (r, c), rad, level in LAMPS:
        r, c, rad = r * size[0] / 1080 + top, c * scale, rad * scale
        lin[..., (rows - r) ** 2 + (cols - c) ** 2 <= rad**2] = level
    return lin, top


def jpeg(encoded: torch.Tensor, quality: int) -> torch.Tensor:
    """8-bit JPEG round trip through Pillow, ``(1, 3, H, W)`` float32 in [0, 1]."""
    from PIL import Image

    arr = (encoded[0].permute(1, 2, 0).clamp(0, 1).numpy() * 255).round().astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=quality)
    out = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"), dtype=np.float32) / 255.0
    return torch.from_numpy(out).permute(2, 0, 1)[None].contiguous()


def blurred_linear(spec: SceneSpec) -> torch.Tensor:
    """The scene's blur in linear light, ``(1, 3, H, W)`` float32 (cached): the forward model of the dense field."""
    path = CACHE / f"long_blur_{spec.size[0]}x{spec.size[1]}_{spec.start}_{spec.scale}.pt"
    if path.is_file():
        return torch.load(path)
    t0 = time.perf_counter()
    canvas, top = sharp_canvas(spec.size)
    cam = camera(spec.size)
    field = td.psf_field(shake_log(spec.start, spec.scale), cam, EXPOSURE, grid=RENDER_GRID, dtype=torch.float32)
    op = td.deconv.FieldOperator(field.kernels[None], spec.size, dtype=torch.float32)
    t, b, left, right = op.margins
    h = spec.size[0]
    lo, hi = top - t, top + h + b
    # the blur brings in real rows above and below where the canvas has them, mirrored ones beyond
    pad_top, pad_bottom = max(0, -lo), max(0, hi - canvas.shape[-2])
    rows = canvas[..., max(lo, 0): min(hi, canvas.shape[-2]), :].float()
    dom = torch.nn.functional.pad(rows, (left, right, pad_top, pad_bottom), mode="reflect")
    with torch.no_grad():
        out = op.forward(dom)
    CACHE.mkdir(parents=True, exist_ok=True)
    torch.save(out, path)
    print(f"rendered {spec.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def scene(spec: SceneSpec, seed: int = 0):
    """``(photo (1, 3, H, W) sRGB JPEG float32, sharp (1, 3, H, W) sRGB float32 with lamps clipped, log, camera)``."""
    blurred = blurred_linear(spec)
    photons, read = ISO[spec.iso]
    noisy = poisson_gaussian_noise(blurred.double().clamp_min(0), photons, read, generator=seed).clamp(0, 1)
    y = jpeg(linear_to_srgb(noisy), spec.quality)
    canvas, top = sharp_canvas(spec.size)
    sharp = linear_to_srgb(canvas[..., top: top + spec.size[0], :].clamp(0, 1)).float()
    return y, sharp, shake_log(spec.start, spec.scale), camera(spec.size)
