"""Degradation: sharp images blurred exactly as a logged motion would blur them, and synthetic hand shake.

:func:`degrade` is the generator behind ``torchdeblur degrade``; :func:`hand_shake` makes IMU logs
of hand-held camera shake for tests, demos and datasets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Tuple, Union

import numpy as np
import torch

from .._check import as_image_batch, check_positive
from ..errors import ShapeError
from ..psf.field import PSFField
from ..imu import ImuLog
from ..photo.noise import add_noise
from ..forward.projective import field_projective_blur
from ..psf.paths import psf_field


@dataclass(frozen=True)
class Degraded:
    """What :func:`degrade` made.

    Attributes:
        blurred: the degraded image, the input's layout (``(B, C, H, W)``, ``(C, H, W)`` or
            ``(H, W)``) and dtype.
        field: the ``1 x 1`` :class:`~torchdeblur.field.PSFField` of the image centre: its
            ``times`` and ``weights`` (``(1, 1, S)``) are the instants the blur averages, and
            ``meta["max_displacement_px"]`` the longest path.
        homographies: ``(S, 3, 3)`` float64, ``t0`` pixels to pixels at each of those instants.
    """

    blurred: torch.Tensor
    field: PSFField
    homographies: torch.Tensor


def degrade(
    image: torch.Tensor,
    log: ImuLog,
    camera,
    exposure: Tuple[float, float],
    *,
    distance: Optional[float] = None,
    noise: Optional[str] = "seed",
    generator: Union[int, torch.Generator] = 0,
) -> Degraded:
    """Blur a sharp image exactly as the logged motion would, then add sensor noise.

    The blur is the exact projective one (:func:`~torchdeblur.projective.projective_blur`, the
    average of the image warped by the camera's homographies), at the instants and time weights
    that :func:`~torchdeblur.psf.psf_field` samples for the image centre; the whole image uses
    them (rolling shutter is not modelled here). The noisy result is clipped to [0, 1], as a
    sensor saturates.

    Args:
        image: ``(B, C, H, W)``, ``(C, H, W)`` or ``(H, W)`` float tensor, values in [0, 1].
        log: :class:`~torchdeblur.imu.ImuLog` covering the exposure.
        camera: :class:`~torchdeblur.camera.Camera` with ``image_size == (H, W)``.
        exposure: ``(t_start, t_end)`` seconds in camera time.
        distance: scene plane distance in metres; ``None`` = far (rotation only).
        noise: a model of :func:`~torchdeblur.noise.add_noise` (``"seed"``, ``"gaussian"``,
            ``"poisson-gaussian"``, ``"quantize"``), with its default parameters, or ``None``
            for none (then nothing is clipped).
        generator: :class:`torch.Generator` or ``int`` seed of the noise; the same seed gives the
            same bytes.

    Returns:
        :class:`Degraded`: the blurred image, the centre's field and the homographies.

    Raises:
        ShapeError: the image's ``(H, W)`` is not ``camera.image_size``. Otherwise as
            :func:`~torchdeblur.psf.psf_field`, :func:`~torchdeblur.projective.projective_blur`
            and :func:`~torchdeblur.noise.add_noise`.

    Example:
        >>> from torchdeblur.camera import Camera
        >>> cam = Camera(focal_length_mm=5.1, pixel_size_mm=0.0017, image_size=(37, 53))
        >>> out = degrade(torch.rand(3, 37, 53, generator=torch.Generator().manual_seed(0)),
        ...               hand_shake(duration=0.5, seed=0), cam, (0.2, 0.25), generator=3)
        >>> out.blurred.shape, out.homographies.shape[1:]
        (torch.Size([3, 37, 53]), torch.Size([3, 3]))
    """
    batch, _ = as_image_batch(image)
    if tuple(batch.shape[-2:]) != tuple(camera.image_size):
        raise ShapeError(f"`image` must have (H, W) = camera.image_size {tuple(camera.image_size)}, "
                         f"got {tuple(batch.shape[-2:])}")
    field = psf_field(log, camera, exposure, grid=(1, 1), distance=distance)
    blurred = field_projective_blur(image, field)
    if noise is not None:
        blurred = add_noise(blurred, noise, generator=generator).clamp(0, 1)
    return Degraded(blurred, field, field.homographies[0])


def hand_shake(
    duration: float = 1.0,
    rate: float = 100.0,
    rms: Sequence[float] = (0.08, 0.08, 0.03),
    band: Sequence[float] = (2.0, 12.0),
    components: int = 12,
    seed: Optional[int] = None,
    generator: Optional[np.random.Generator] = None,
) -> ImuLog:
    """A gyro log of hand shake: band-limited angular velocity, smooth and zero-mean.

    Physiological tremor and the slower sway of a hand-held phone sit mostly between 2 and
    12 Hz; each IMU axis gets a sum of ``components`` sinusoids with random frequencies in
    ``band`` and random phases, scaled to the requested RMS. The default RMS (0.08 rad/s about
    the IMU x and y axes, 0.03 about z) blurs a 12 MP photo by about 10-30 px in 0.1 s.

    Args:
        duration: seconds.
        rate: samples per second.
        rms: ``(3,)`` RMS angular velocity per IMU axis, rad/s.
        band: ``(low, high)`` frequency band, Hz.
        components: sinusoids per axis.
        seed: integer seed; or pass ``generator``. The same seed gives the same log.
        generator: a NumPy ``Generator`` (takes precedence over ``seed``).

    Returns:
        :class:`~torchdeblur.imu.ImuLog` with ``time`` from 0 and ``gyro`` only.

    Example:
        >>> log = hand_shake(duration=0.5, seed=0)
        >>> log.gyro.shape
        (51, 3)
    """
    check_positive(duration, "duration")
    check_positive(rate, "rate")
    rng = generator if generator is not None else np.random.default_rng(seed)
    n = int(round(duration * rate)) + 1
    t = np.arange(n) / rate
    low, high = float(band[0]), float(band[1])
    freq = rng.uniform(low, high, (components, 3))
    phase = rng.uniform(0.0, 2.0 * np.pi, (components, 3))
    amp = rng.rayleigh(1.0, (components, 3))
    w = np.einsum("cj,ncj->nj", amp, np.sin(2.0 * np.pi * freq[None] * t[:, None, None] + phase[None]))
    # each sinusoid has mean square amp^2 / 2
    w *= np.asarray(rms, dtype=np.float64) / np.sqrt(0.5 * (amp**2).sum(0))
    return ImuLog(time=t, gyro=w)
