"""What the scripts share: cameras, IMU logs, sharp images, kernels and fields to test on, and timing.

Imported as a sibling module (``from _scenes import ...``): a script run as
``python scripts/NAME.py`` has ``scripts/`` on its path, and the test suite puts it there
(``pythonpath`` in ``pyproject.toml``). Every builder is deterministic (seeded), returns float64
unless told otherwise and follows DESIGN section 3 (images ``(B, C, H, W)`` in [0, 1], kernels
odd with zero displacement on the centre pixel, ``t0`` pixels to ``t`` pixels homographies).
"""

from __future__ import annotations

import math
import time
from functools import lru_cache
from pathlib import Path
from typing import Callable, Optional, Sequence, Tuple

import numpy as np
import torch

from torchdeblur.camera import Camera
from torchdeblur.field import PSFField, cell_centres
from torchdeblur.imu import ImuLog
from torchdeblur.psf import displacements, rasterize
from torchdeblur.rotation import cumulative_product, rotvec_to_matrix

PIXEL_MM = 0.0017
"""Pixel pitch of the iPhone 13 wide camera, mm (``configs/cameras/iphone13-wide.yaml``)."""
FOCAL_PX = 3000.0
"""Its focal length in pixels: 5.1 mm / 1.7 µm."""
SIZE = (37, 53)
"""The odd, non-square test size (DESIGN section 3: catches H/W swaps)."""


# ----------------------------------------------------------------------------------------------
# cameras and motion
# ----------------------------------------------------------------------------------------------


def camera(size: Tuple[int, int] = SIZE, focal_px: float = FOCAL_PX, **kwargs) -> Camera:
    """A pinhole camera of ``size = (H, W)`` with ``focal_px`` pixels of focal length.

    ``kwargs`` go to :class:`~torchdeblur.camera.Camera` (``cam_R_imu``, ``readout_time``,
    smoothing, ...). The principal point is the image centre ``((W - 1) / 2, (H - 1) / 2)``.
    """
    return Camera(focal_length_mm=focal_px * PIXEL_MM, pixel_size_mm=PIXEL_MM, image_size=size, **kwargs)


def constant_rate_log(omega: Sequence[float], duration: float = 1.0, rate_hz: float = 100.0, t0: float = 0.0) -> ImuLog:
    """A gyro log of constant angular velocity ``omega`` ``(3,)`` rad/s, ``duration * rate_hz + 1``
    samples from ``t0``: paths with an analytic end (``-f tan(w T)`` for a pan about y)."""
    n = int(round(duration * rate_hz)) + 1
    t = t0 + np.arange(n) / rate_hz
    return ImuLog(time=t, gyro=np.tile(np.asarray(omega, dtype=np.float64), (n, 1)))


def smooth_rate(t: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """A smooth 3-axis angular velocity ``(N, 3)`` rad/s at times ``t`` ``(N,)`` (peaks 0.2/0.3/0.1 x ``scale``)."""
    t = np.asarray(t, dtype=np.float64)
    return scale * np.stack([0.2 * np.sin(7 * t + 0.3), 0.3 * np.cos(5 * t), 0.1 * np.sin(3 * t + 1.0)], axis=-1)


def rotation_homographies(log: ImuLog, focal_px: float, size: Tuple[int, int]) -> torch.Tensor:
    """``(S, 3, 3)`` float64 ``K R(t)^T K^-1`` at every sample of ``log`` (``t0`` = its first sample).

    ``R`` integrates the samples directly, ``dR/dt = R [w]x`` with the midpoint rate and the
    exponential map per step (no spline), so a log sampled at a few kHz gives the exact
    rotation-only blur of a camera with ``focal_px`` and principal point at the centre of
    ``size = (H, W)``.
    """
    w, t = log.gyro, log.time
    steps = rotvec_to_matrix(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None])
    rot = np.concatenate([np.eye(3)[None], cumulative_product(steps)])
    h, wd = size
    k = np.array([[focal_px, 0.0, (wd - 1) / 2], [0.0, focal_px, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return torch.from_numpy(k @ np.transpose(rot, (0, 2, 1)) @ np.linalg.inv(k))


def field_from_homographies(hom: torch.Tensor, size: Tuple[int, int], grid: Tuple[int, int],
                            kernel_size: Optional[int] = None, dtype: torch.dtype = torch.float64) -> PSFField:
    """The true PSF field of ``hom`` ``(S, 3, 3)``: each cell centre's path, equal time weights.

    Returns a :class:`~torchdeblur.field.PSFField` of ``grid = (gh, gw)`` kernels ``(gh, gw, k, k)``
    for an image of ``size = (H, W)``; ``k`` is the smallest odd size that holds every path unless
    ``kernel_size`` is given.
    """
    kernels = rasterize(displacements(hom, cell_centres(size, grid).reshape(-1, 2)), kernel_size=kernel_size)
    return PSFField.from_kernels(kernels.reshape(*grid, *kernels.shape[-2:]).to(dtype), size)


# ----------------------------------------------------------------------------------------------
# sharp images
# ----------------------------------------------------------------------------------------------


@lru_cache(maxsize=None)
def _camera_photo() -> np.ndarray:
    import skimage.data

    return skimage.data.camera().astype(np.float64) / 255.0


def tiled_photo(h: int = SIZE[0], w: int = SIZE[1], dtype: torch.dtype = torch.float64, channels: int = 1,
                batch: int = 1) -> torch.Tensor:
    """A small natural image of any size, ``(batch, channels, h, w)`` in [0, 1].

    scikit-image's ``camera`` at every 6th pixel (86 x 74), tiled to ``(h, w)``; each plane is
    rolled by another amount, so no two channels or images of the batch are equal.
    """
    img = _camera_photo()[100::6, 60::6]
    reps = (math.ceil(h / img.shape[0]), math.ceil(w / img.shape[1]))
    img = np.tile(img, reps)[:h, :w]
    x = torch.from_numpy(np.ascontiguousarray(img)).to(dtype)
    out = torch.stack([torch.roll(x, (3 * i, 5 * i), (0, 1)) for i in range(batch * channels)])
    return out.reshape(batch, channels, h, w)


def photo(size: Tuple[int, int], name: str = "astronaut", grey: bool = False,
          dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """A scikit-image photo resized to ``size = (H, W)`` (bicubic, anti-aliased), ``(1, C, H, W)`` in [0, 1].

    ``C = 3``; a grey source is repeated to three channels, and ``grey=True`` gives ``C = 1``
    (the luminance of a colour source).
    """
    from skimage import data
    from skimage.color import rgb2gray
    from skimage.transform import resize

    img = getattr(data, name)()
    if grey:
        img = (rgb2gray(img) if img.ndim == 3 else img / 255.0)[..., None]
    elif img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    img = np.clip(resize(img, size, order=3, anti_aliasing=True), 0, 1)
    return torch.from_numpy(img).permute(2, 0, 1)[None].to(dtype)


# ----------------------------------------------------------------------------------------------
# kernels
# ----------------------------------------------------------------------------------------------


def normalised(k: torch.Tensor) -> torch.Tensor:
    """``k`` ``(..., kh, kw)`` divided by its sum over the last two dimensions."""
    return k / k.sum(dim=(-2, -1), keepdim=True)


def delta_kernel(k: int = 3) -> torch.Tensor:
    """The ``(k, k)`` float64 identity kernel (1 on the centre pixel ``(k // 2, k // 2)``)."""
    d = torch.zeros(k, k, dtype=torch.float64)
    d[k // 2, k // 2] = 1.0
    return d


def asym_kernel(k: int, seed: int = 0, lead: Tuple[int, ...] = ()) -> torch.Tensor:
    """An asymmetric positive kernel ``(*lead, k, k)`` float64 summing to 1: a bent line plus a
    little everywhere (asymmetric, so that a flip or a transpose shows; STYLE 11)."""
    g = torch.Generator().manual_seed(seed)
    ker = 0.02 * torch.rand(*lead, k, k, generator=g, dtype=torch.float64)
    c = k // 2
    for i in range(k):
        ker[..., c + (i - c) // 3, i] += 1.0 + i / k
    return normalised(ker)


def random_kernels(grid: Tuple[int, int], k: int, dtype: torch.dtype = torch.float64, seed: int = 0) -> torch.Tensor:
    """``(gh, gw, k, k)`` random positive kernels (uniform cubed: a few bright pixels), each summing to 1."""
    g = torch.Generator().manual_seed(seed)
    return normalised(torch.rand(*grid, k, k, generator=g, dtype=dtype) ** 3)


def motion_psf(k: int, seed: int) -> torch.Tensor:
    """An asymmetric smooth motion PSF ``(k, k)`` float64 (``k`` odd): a random sum of sinusoids
    from the centre, reaching ``k // 2 - 1`` px, rasterised (Algorithm 2)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 4 * k)
    a = rng.normal(size=(2, 4))
    ph = rng.uniform(0, 2 * np.pi, size=(2, 4))
    f = np.arange(1, 5)
    path = np.stack([(a[i][:, None] * np.sin(np.pi * f[:, None] * t[None] + ph[i][:, None])).sum(0) for i in range(2)], -1)
    path -= path[0]
    path *= (k // 2 - 1) / np.abs(path).max()
    return rasterize(torch.from_numpy(path)[None], kernel_size=k)[0]


# ----------------------------------------------------------------------------------------------
# timing
# ----------------------------------------------------------------------------------------------


def median_time(fn: Callable[[], object], repeats: int, warmup: bool = True) -> float:
    """Median wall time of ``repeats`` calls of ``fn``, seconds, after one untimed call when
    ``warmup`` (allocator, FFT plans); STYLE 13: benchmarks print medians."""
    if warmup:
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def write_results(path, text: str, echo: bool = False) -> Path:
    """Write a script's markdown results to ``path`` (folders made as needed), print them first
    with ``echo``, say where, and return the path."""
    if echo:
        print(text)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"written {out}")
    return out


def child_json(code: str, *args: str, env=None) -> dict:
    """Run ``code`` in a fresh Python process (with ``args``) and return the JSON object it printed last."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def repeats_and_out(argv, doc: str, repeats: int, name: str):
    """The arguments of a timing script: ``--repeats`` and ``--out`` (default ``scripts/results/NAME.md``)."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=repeats)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / f"{name}.md"))
    return ap.parse_args(argv)
