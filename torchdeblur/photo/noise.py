"""Noise models: image noise (the seed's 8-bit model, Gaussian, Poisson-Gaussian, quantisation)
and PSF timing noise (shifts of the sample times a PSF is computed from).

Reproducibility:
    Every random function takes an explicit ``generator``: a :class:`torch.Generator` or an
    ``int`` seed (turned into ``torch.Generator("cpu").manual_seed(seed)``). Nothing global is
    seeded or drawn from. Noise is drawn on the generator's device and moved to the image's, so
    a CPU generator gives the same noise for a CPU and a CUDA image; the same generator state,
    image shape and dtype give bit-identical results. A generator passed in is advanced (two
    calls with the same generator give different noise); pass an ``int`` to repeat a draw.

Convention:
    Images are float tensors with values in [0, 1], any shape (``(B, C, H, W)``, ``(C, H, W)``,
    ``(H, W)``). Nothing is clipped unless the model clips (the seed's 8-bit model, quantisation)
    or ``clip=True`` is asked for. Times are seconds.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Tuple, Union

import numpy as np
import torch

from .._check import check_choice, check_float_tensor, check_int, check_positive, choose
from ..errors import InputTypeError, InputValueError, ShapeError

__all__ = [
    "as_generator",
    "seed_noise",
    "gaussian_noise",
    "poisson_gaussian_noise",
    "quantize",
    "IMAGE_NOISE",
    "add_noise",
    "per_axis_time_shift",
    "shared_time_offset",
    "timing_noise",
    "TIMING_NOISE",
]

GeneratorLike = Union[torch.Generator, int]


def as_generator(generator: GeneratorLike, name: str = "generator") -> torch.Generator:
    """Return ``generator`` itself, or a new CPU generator seeded with it when it is an ``int``.

    Raises:
        InputTypeError: anything else (``None`` included: there is no hidden global default).

    Example:
        >>> g = as_generator(7)
        >>> bool(torch.equal(torch.rand(3, generator=g), torch.rand(3, generator=as_generator(7))))
        True
    """
    if isinstance(generator, torch.Generator):
        return generator
    if isinstance(generator, (int, np.integer)) and not isinstance(generator, bool):
        return torch.Generator(device="cpu").manual_seed(int(generator))
    raise InputTypeError(
        f"`{name}` must be a torch.Generator or an int seed, got {type(generator).__name__}; "
        "noise is never drawn from the global random state"
    )


def _draw_dtype(dtype: torch.dtype) -> torch.dtype:
    return torch.float64 if dtype == torch.float64 else torch.float32


def _randn(image: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    z = torch.randn(image.shape, generator=generator, dtype=_draw_dtype(image.dtype), device=generator.device)
    return z.to(image.device)


def seed_noise(image: torch.Tensor, *, generator: GeneratorLike, round_input: bool = True) -> torch.Tensor:
    """The seed's 8-bit noise model: ``clip(rint(255 x) + rint(n), 0, 255) / 255``, ``n ~ N(0, 1)``.

    The thesis blurs a ``uint8`` image (so ``255 x`` is already an integer), adds standard
    normal noise rounded to integers (``numpy.rint``) and clips to ``[0, 255]``: in [0, 1] units
    a noise of standard deviation ``1 / 255`` quantised to the 8-bit grid.

    Args:
        image: float tensor, values in [0, 1], any shape.
        generator: :class:`torch.Generator` or ``int`` seed.
        round_input: round ``255 x`` to integers first, as the seed's ``uint8`` image is (the
            default). ``False`` adds the rounded noise to ``255 x`` unrounded.

    Returns:
        Noisy image, same shape, dtype and device; values in [0, 1] (multiples of 1/255 with
        ``round_input``).

    Raises:
        InputTypeError: non-float image, bad generator. InputValueError: NaN/Inf in the image.

    Example:
        >>> y = seed_noise(torch.full((2, 3), 0.5), generator=0)
        >>> bool(torch.allclose(y * 255, (y * 255).round(), atol=1e-4))
        True
    """
    check_float_tensor(image, "image")
    g = as_generator(generator)
    scaled = image.to(_draw_dtype(image.dtype)) * 255.0
    if round_input:
        scaled = torch.round(scaled)
    noisy = (scaled + torch.round(_randn(image, g).to(scaled.dtype))).clamp(0.0, 255.0) / 255.0
    return noisy.to(image.dtype)


def gaussian_noise(image: torch.Tensor, sigma: float, *, generator: GeneratorLike, clip: bool = False) -> torch.Tensor:
    """Additive white Gaussian noise: ``x + sigma n``, ``n ~ N(0, 1)`` per pixel.

    Args:
        image: float tensor, any shape.
        sigma: standard deviation in image units (``1 / 255`` is one 8-bit level), ``>= 0``.
        generator: :class:`torch.Generator` or ``int`` seed.
        clip: clip the result to [0, 1] (off by default: clipping biases the noise).

    Returns:
        Noisy image, same shape, dtype and device.

    Example:
        >>> y = gaussian_noise(torch.zeros(100_000), 0.1, generator=1)
        >>> round(float(y.std()), 2)
        0.1
    """
    check_float_tensor(image, "image")
    sigma = check_positive(sigma, "sigma", strict=False)
    g = as_generator(generator)
    noisy = image.to(_draw_dtype(image.dtype)) + sigma * _randn(image, g)
    if clip:
        noisy = noisy.clamp(0.0, 1.0)
    return noisy.to(image.dtype)


def poisson_gaussian_noise(
    image: torch.Tensor,
    photons: float,
    read_sigma: float = 0.0,
    *,
    generator: GeneratorLike,
    clip: bool = False,
) -> torch.Tensor:
    """Shot noise plus read noise: ``Poisson(photons x) / photons + read_sigma n``.

    The variance at a pixel of value ``x`` is ``x / photons + read_sigma ** 2``; the mean is
    ``x``. ``photons`` is the expected number of photo-electrons at value 1 (the full well at
    white), so a brighter exposure (lower ISO) has a larger ``photons``.

    Args:
        image: float tensor, values in [0, 1], any shape. Values below 0 by no more than
            ``1e-3`` (round-off from a blur) count as 0 photons; lower values are refused.
        photons: photo-electrons at value 1, ``> 0``.
        read_sigma: standard deviation of the read noise in image units, ``>= 0``.
        generator: :class:`torch.Generator` or ``int`` seed.
        clip: clip the result to [0, 1].

    Returns:
        Noisy image, same shape, dtype and device.

    Raises:
        InputValueError: ``photons <= 0``, ``read_sigma < 0``, image values below ``-1e-3``.

    Example:
        >>> y = poisson_gaussian_noise(torch.full((200_000,), 0.25), photons=100.0, generator=2)
        >>> round(float(y.var()) * 100 / 0.25, 1)   # shot-noise variance x / photons
        1.0
    """
    check_float_tensor(image, "image")
    photons = check_positive(photons, "photons")
    read_sigma = check_positive(read_sigma, "read_sigma", strict=False)
    g = as_generator(generator)
    if image.numel() and float(image.min()) < -1e-3:
        raise InputValueError(
            f"`image` must be non-negative for shot noise (values in [0, 1]), got minimum {float(image.min()):.3g}"
        )
    dt = _draw_dtype(image.dtype)
    rate = (image.to(dt).clamp_min(0.0) * photons).to(device=g.device)
    counts = torch.poisson(rate, generator=g).to(image.device)
    noisy = counts / photons
    if read_sigma > 0:
        noisy = noisy + read_sigma * _randn(image, g)
    if clip:
        noisy = noisy.clamp(0.0, 1.0)
    return noisy.to(image.dtype)


def quantize(image: torch.Tensor, bits: int = 8) -> torch.Tensor:
    """Round to ``2 ** bits`` levels over [0, 1] (clipping to [0, 1] first), as an ADC or a file format would.

    Deterministic (no generator): ``round(clip(x, 0, 1) (2^b - 1)) / (2^b - 1)``.

    Args:
        image: float tensor, any shape.
        bits: ``1 ... 24``.

    Returns:
        Quantised image, same shape, dtype and device.

    Example:
        >>> quantize(torch.tensor([0.0, 0.2, 0.5, 1.2]), bits=2)
        tensor([0.0000, 0.3333, 0.6667, 1.0000])
    """
    check_float_tensor(image, "image")
    bits = check_int(bits, "bits", minimum=1)
    if bits > 24:
        raise InputValueError(f"`bits` must be at most 24, got {bits}")
    levels = float(2**bits - 1)
    dt = _draw_dtype(image.dtype)
    return (torch.round(image.to(dt).clamp(0.0, 1.0) * levels) / levels).to(image.dtype)


IMAGE_NOISE: Dict[str, Callable[..., torch.Tensor]] = {
    "seed": seed_noise,
    "gaussian": gaussian_noise,
    "poisson_gaussian": poisson_gaussian_noise,
}
"""Image noise models by name (each with its own parameters; all take ``generator=``)."""


def add_noise(
    image: torch.Tensor,
    model: str = "seed",
    *,
    generator: GeneratorLike,
    sigma: float = 0.01,
    photons: float = 1000.0,
    read_sigma: float = 0.002,
    bits: int = 8,
) -> torch.Tensor:
    """Apply a named noise model with its parameters: the entry point of the command line.

    Args:
        image: float tensor, values in [0, 1], any shape.
        model: ``"seed"`` (:func:`seed_noise`), ``"gaussian"`` (:func:`gaussian_noise`, uses
            ``sigma``), ``"poisson-gaussian"`` or ``"poisson_gaussian"``
            (:func:`poisson_gaussian_noise`, uses ``photons`` and ``read_sigma``) or
            ``"quantize"`` (:func:`quantize`, uses ``bits``; deterministic).
        generator: :class:`torch.Generator` or ``int`` seed (checked for every model).
        sigma, photons, read_sigma, bits: the models' parameters; each model uses only its own.

    Returns:
        Noisy image, same shape, dtype and device.

    Raises:
        InputValueError: unknown ``model`` (the message lists the names).

    Example:
        >>> y = add_noise(torch.full((4, 4), 0.5), "gaussian", generator=0, sigma=0.0)
        >>> bool(torch.equal(y, torch.full((4, 4), 0.5)))
        True
    """
    models = {
        "seed": lambda g: seed_noise(image, generator=g),
        "gaussian": lambda g: gaussian_noise(image, sigma, generator=g),
        "poisson_gaussian": lambda g: poisson_gaussian_noise(image, photons, read_sigma, generator=g),
        "quantize": lambda g: quantize(image, bits),
    }
    name = model.replace("-", "_") if isinstance(model, str) else model
    run = choose(models, name, "model")
    return run(as_generator(generator))


# ----------------------------------------------------------------------------------------------
# PSF timing noise
# ----------------------------------------------------------------------------------------------


def _times(times, name: str = "times") -> Tuple[torch.Tensor, Callable]:
    if isinstance(times, torch.Tensor):
        if not (times.is_floating_point() or times.dtype in (torch.int32, torch.int64)):
            raise InputTypeError(f"`{name}` must be a real tensor or array, got dtype {times.dtype}")
        t = times.detach().to("cpu", torch.float64)
        device = times.device

        def back(x):
            return x.to(device)

    else:
        try:
            arr = np.asarray(times, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputTypeError(f"`{name}` must be a numeric array, got {type(times).__name__}: {exc}") from None
        t = torch.from_numpy(arr.copy())

        def back(x):
            return x.numpy()

    if t.ndim != 1:
        raise ShapeError(f"`{name}` must have shape (S,), got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise InputValueError(f"`{name}` must be finite")
    return t, back


def _uniform(n: int, amplitude: float, g: torch.Generator) -> torch.Tensor:
    return (torch.rand(n, generator=g, dtype=torch.float64, device=g.device).cpu() * 2.0 - 1.0) * amplitude


def per_axis_time_shift(
    times,
    amplitude: float,
    *,
    generator: GeneratorLike,
    axes: int = 3,
    bounds: Optional[Tuple[float, float]] = None,
):
    """The seed's PSF timing noise: every sensor axis read at times shifted by its own ``U(-a, a)``.

    The thesis' ``Interval.apply(noise=a)`` samples each spline (gyro x, y, z) over the
    exposure shifted by an independent uniform offset: a crude model of sensor reading delay in
    which the axes are out of step with each other (``noise="seed"``). With ``bounds`` it
    also copies the seed's edge rule: if ``times[0] + a < bounds[0]`` or
    ``times[-1] + a > bounds[1]`` every offset changes sign (the seed tests the amplitude, not
    the drawn offset, so near the end of a log all shifts flip).

    Args:
        times: ``(S,)`` sample times, seconds (NumPy array or tensor).
        amplitude: ``a >= 0``, seconds.
        generator: :class:`torch.Generator` or ``int`` seed.
        axes: number of independently shifted axes (3 for a gyroscope).
        bounds: optional ``(start, end)`` of the log for the seed's sign flip.

    Returns:
        ``(axes, S)`` shifted times, float64, NumPy if ``times`` was NumPy (or a list), else a
        tensor on its device. The offsets are ``result - times``.

    Example:
        >>> out = per_axis_time_shift(np.linspace(0.0, 0.1, 5), 0.01, generator=0)
        >>> out.shape, bool(np.ptp(out - np.linspace(0.0, 0.1, 5), axis=1).max() < 1e-12)
        ((3, 5), True)
    """
    t, back = _times(times)
    a = check_positive(amplitude, "amplitude", strict=False)
    axes = check_int(axes, "axes", minimum=1)
    g = as_generator(generator)
    shift = _uniform(axes, a, g)
    if bounds is not None:
        lo, hi = (float(v) for v in bounds)
        if t.numel() and (float(t[0]) + a < lo or float(t[-1]) + a > hi):
            shift = -shift
    return back(t[None, :] + shift[:, None])


def shared_time_offset(times, amplitude: float, *, generator: GeneratorLike, distribution: str = "uniform"):
    """One timing offset for all axes: a sensor delay between the IMU and the shutter clock.

    Args:
        times: ``(S,)`` sample times, seconds.
        amplitude: ``a >= 0``, seconds: ``U(-a, a)`` for ``"uniform"``, standard deviation for
            ``"normal"``.
        generator: :class:`torch.Generator` or ``int`` seed.
        distribution: ``"uniform"`` or ``"normal"``.

    Returns:
        ``(S,)`` shifted times (``times + delta``), float64, NumPy or tensor like ``times``.

    Example:
        >>> t = np.array([0.0, 0.05, 0.1])
        >>> d = shared_time_offset(t, 0.02, generator=3) - t
        >>> bool(np.allclose(d, d[0]) and abs(d[0]) <= 0.02)
        True
    """
    t, back = _times(times)
    a = check_positive(amplitude, "amplitude", strict=False)
    check_choice(distribution, ("uniform", "normal"), "distribution")
    g = as_generator(generator)
    if distribution == "uniform":
        delta = _uniform(1, a, g)
    else:
        delta = torch.randn(1, generator=g, dtype=torch.float64, device=g.device).cpu() * a
    return back(t + delta)


TIMING_NOISE: Dict[str, Callable] = {"seed": per_axis_time_shift, "offset": shared_time_offset}
"""PSF timing noise models: ``"seed"`` (per-axis shifts, ``(3, S)``), ``"offset"`` (shared, ``(S,)``)."""


def timing_noise(times, model: str, amplitude: float, *, generator: GeneratorLike):
    """Shift PSF sample times with a named model of :data:`TIMING_NOISE`.

    Args:
        times: ``(S,)`` seconds.
        model: ``"seed"`` (each gyro axis its own ``U(-a, a)`` shift: ``(3, S)``) or
            ``"offset"`` (one shared ``U(-a, a)`` delay: ``(S,)``).
        amplitude: seconds.
        generator: :class:`torch.Generator` or ``int`` seed.

    Returns:
        Shifted times, ``(3, S)`` or ``(S,)``.

    Example:
        >>> timing_noise(np.zeros(4), "offset", 0.0, generator=0).tolist()
        [0.0, 0.0, 0.0, 0.0]
    """
    return choose(TIMING_NOISE, model, "model")(times, amplitude, generator=generator)
