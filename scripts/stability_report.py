"""Stability report: the stiff and extreme cases of DESIGN section 9, one row each.

Every case runs through the public functions and has a stated expectation: either one of the
library's errors (:mod:`torchdeblur.errors`) whose message names what is wrong, or a finite
result whose error against a reference (an analytic answer, the exact projective blur, SciPy /
scikit-image, a float64 run, the sharp image) is within a stated bound. ``tests/test_stability.py``
imports :data:`CASES` from here and asserts each expectation; this script runs the same cases and
prints a markdown table (case, outcome, error against the reference, float32 vs float64
difference, time), also written to ``scripts/results/stability_report.md`` (committed).

Field deconvolution cases go through :func:`torchdeblur.pipeline.deblur`, one set per method of
:data:`torchdeblur.deconv.METHODS`; single-PSF cases call the deconvolvers themselves.

    flock /tmp/torchdeblur-bench.lock python scripts/stability_report.py [--out scripts/results/stability_report.md]

Finishes in well under two minutes on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass, field as dc_field
from pathlib import Path
from typing import Any, Callable, List, Optional, Tuple

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "scripts" / "results"

from torchdeblur import projective_blur, spatially_variant_blur  # noqa: E402
from torchdeblur.deconv import METHODS as DECONV_METHODS  # noqa: E402
from torchdeblur.deconv import richardson_lucy, unsupervised_wiener, unsupervised_wiener_skimage, wiener  # noqa: E402
from torchdeblur.deconv.hyper_laplacian import hyper_laplacian  # noqa: E402
from torchdeblur.errors import (  # noqa: E402
    ExposureError, ImuFormatError, InputTypeError, InputValueError, ProjectionError, ShapeError, TorchDeblurError,
    TorchDeblurWarning,
)
from torchdeblur.field import PSFField  # noqa: E402
from torchdeblur.imu import STANDARD_GRAVITY, ImuLog, read_imu  # noqa: E402
from torchdeblur.motion import Motion  # noqa: E402
from torchdeblur.pipeline import deblur as pipeline_deblur  # noqa: E402
from torchdeblur.psf import displacements, homographies, psf_field, rasterize  # noqa: E402
from torchdeblur.windows import partition_windows  # noqa: E402

from _scenes import (  # noqa: E402
    FOCAL_PX,
    SIZE,
    asym_kernel,
    camera,
    constant_rate_log,
    delta_kernel,
    normalised,
    smooth_rate,
    tiled_photo,
)

# ----------------------------------------------------------------------------------------------
# case objects
# ----------------------------------------------------------------------------------------------


@dataclass
class Result:
    """What a finite case returned.

    Attributes:
        output: the main output (tensor or array): checked to be finite, compared between the
            float32 and the float64 run.
        error: its error against the case's reference (units in ``Case.reference``).
        extra: further outputs that must be finite too.
        note: a short remark for the report (e.g. a measured growth rate).
    """

    output: Any
    error: float
    extra: Tuple[Any, ...] = ()
    note: str = ""


@dataclass(frozen=True)
class Case:
    """One stiff or extreme case and what must come of it.

    Attributes:
        name: ``group/what``.
        run: ``run(dtype) -> Result``; ``dtype`` is the float dtype of the images or kernels.
        raises, match: the library error expected and a regex its message must match; ``None``
            for a finite case.
        reference, bound: what ``Result.error`` is measured against, and its largest value.
        warns, warn_match: a library warning the case must give (else it must give none).
        dtype_bound: largest ``max |float32 run - float64 run|`` of ``Result.output``; ``None``
            where dtype does not enter.
        xfail: why the case fails today (a bug in a module owned by someone else), or ``""``.
    """

    name: str
    run: Callable[[torch.dtype], Result]
    raises: Optional[type] = None
    match: str = ""
    reference: str = ""
    bound: Optional[float] = None
    warns: Optional[type] = None
    warn_match: str = ""
    dtype_bound: Optional[float] = None
    xfail: str = ""

    @property
    def group(self) -> str:
        return self.name.split("/")[0]


CASES: List[Case] = []


def case(name: str, **kwargs):
    """Decorator: register ``run`` as a case."""

    def register(run):
        CASES.append(Case(name=name, run=run, **kwargs))
        return run

    return register


# ----------------------------------------------------------------------------------------------
# shared inputs
# ----------------------------------------------------------------------------------------------

H, W = SIZE


def ndi_convolve(x: torch.Tensor, k: torch.Tensor, mode: str = "mirror") -> torch.Tensor:
    """SciPy reference: true convolution of every ``(H, W)`` plane, centre ``k // 2``.

    ``mirror`` is the library's ``reflect`` (about the edge pixel)."""
    from scipy import ndimage

    x64 = x.detach().double().cpu().numpy()
    k64 = k.detach().double().cpu().numpy()
    out = np.empty_like(x64)
    for idx in np.ndindex(x64.shape[:-2]):
        out[idx] = ndimage.convolve(x64[idx], k64, mode=mode)
    return torch.from_numpy(out)


def eff_reference(x: torch.Tensor, kernels: torch.Tensor, window: str = "hat") -> torch.Tensor:
    """SciPy reference of the efficient-filter-flow sum ``b = sum_ij K_ij * (w_ij . P x)``,
    reflect border: pad, weight by the windows (their product over the padded extent), convolve
    each piece with SciPy, crop."""
    from scipy import ndimage

    gh, gw, k, _ = kernels.shape
    r = k // 2
    img = x.double().numpy()
    h, w = img.shape
    padded = np.pad(img, r, mode="reflect")
    rows = partition_windows(h, gh, window=window, margin=r).dense().numpy()
    cols = partition_windows(w, gw, window=window, margin=r).dense().numpy()
    out = np.zeros_like(padded)
    for i in range(gh):
        for j in range(gw):
            piece = padded * rows[i][:, None] * cols[j][None, :]
            out += ndimage.convolve(piece, kernels[i, j].double().numpy(), mode="constant", cval=0.0)
    return torch.from_numpy(out[r:r + h, r:r + w])


def max_abs(a, b) -> float:
    a = a.double() if isinstance(a, torch.Tensor) else torch.as_tensor(np.asarray(a, dtype=np.float64))
    b = b.double() if isinstance(b, torch.Tensor) else torch.as_tensor(np.asarray(b, dtype=np.float64))
    return float((a - b).abs().max()) if a.numel() else 0.0


def rms(a, b=None) -> float:
    d = a.double() if b is None else a.double() - b.double()
    return float(d.pow(2).mean().sqrt())


def blur(x, field, **kw):
    return spatially_variant_blur(x, field, **kw)


# ----------------------------------------------------------------------------------------------
# motion
# ----------------------------------------------------------------------------------------------


@case("motion/rate-10rad/s-pan", reference="analytic path end -f tan(w T), px", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    rate, dur = 10.0, 1e-3  # 30 px in 1 ms
    fld = psf_field(constant_rate_log([0.0, rate, 0.0]), camera(), (0.2, 0.2 + dur), grid=(1, 1), dtype=dtype)
    end = float(fld.paths[0, 0, -1, 0])
    return Result(fld.kernels, abs(end + FOCAL_PX * math.tan(rate * dur)), (fld.paths,),
                  note=f"k = {fld.kernel_size}, {fld.meta['samples']} samples")


@case("motion/rate-10rad/s-3-axes-so3", reference="rotation vs DOP853 ODE solve of dR/dt = R[w]x, rad", bound=1e-7)
def _(dtype):
    from scipy.integrate import solve_ivp

    from torchdeblur.rotation import hat, rotation_angle

    t = np.linspace(0.0, 2.0, 401)
    w = 10.0 * np.sin(2 * np.pi * np.array([[0.7, 1.3, 2.1]]) * t[:, None] + np.array([[0.1, 1.0, 2.0]]))
    log = ImuLog(time=t, gyro=w)
    motion = Motion(log, camera(), (0.1, 1.9))
    times = np.linspace(0.1, 1.9, 19)
    ours = motion.trajectory(times).rotations

    def rhs(tt, y):
        return (y.reshape(3, 3) @ hat(motion.angular_velocity(np.array([tt]))[0])).ravel()

    sol = solve_ivp(rhs, (times[0], times[-1]), np.eye(3).ravel(), t_eval=times, rtol=1e-12, atol=1e-12, method="DOP853")
    ref = sol.y.T.reshape(-1, 3, 3)
    err = float(rotation_angle(np.swapaxes(ours, -1, -2) @ ref).max())
    turned = float(rotation_angle(ours).max())
    return Result(ours, err, note=f"turns up to {turned:.2f} rad")


@case("motion/rate-10rad/s-blur-vs-exact", reference="spatially_variant_blur vs projective_blur, RMS / RMS(blur - sharp)",
      bound=0.1, dtype_bound=1e-5)
def _(dtype):
    # 10 rad/s about an oblique axis for 1.5 ms: about 45 px of blur, PSFs vary over the image
    omega = 10.0 * np.array([0.3, 1.0, 0.6]) / np.linalg.norm([0.3, 1.0, 0.6])
    log = constant_rate_log(omega, rate_hz=200.0)
    cam = camera((61, 81))
    fld = psf_field(log, cam, (0.2, 0.2015), grid=(3, 4), dtype=dtype)
    times = fld.times[0, 0].numpy()
    hs = homographies(log, cam, times)
    x = tiled_photo(61, 81, dtype)
    approx = blur(x, fld)
    exact = projective_blur(x, hs, fld.weights[0, 0])
    return Result(approx, rms(approx, exact) / rms(exact, x), note=f"blur {fld.meta['max_displacement_px']:.1f} px, k = {fld.kernel_size}")


@case("motion/rate-10rad/s-behind-camera", raises=ProjectionError, match="behind the camera")
def _(dtype):
    psf_field(constant_rate_log([0.0, 10.0, 0.0]), camera(), (0.2, 0.5), grid=(3, 4), dtype=dtype)  # 3 rad: past 90 deg


@case("motion/kernel-too-large-for-memory", raises=InputValueError, match="MAX_KERNEL_ELEMENTS")
def _(dtype):
    psf_field(constant_rate_log([0.0, 10.0, 0.0]), camera(), (0.2, 0.3), grid=(3, 4), dtype=dtype)  # 1 rad: k = 9347


@case("motion/too-many-integration-substeps", raises=InputValueError, match="needs 3e\\+07 substeps.*MAX_SUBSTEPS")
def _(dtype):
    # 2000 s at 300 rad/s (a gyro in deg/s read as rad/s, over a whole log): 3e7 substeps, 13 GB
    t = np.linspace(-1000.0, 1000.0, 12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)  # "looks like deg/s"
        log = ImuLog(time=t, gyro=np.tile([0.0, 300.0, 0.0], (12, 1)))
    psf_field(log, camera((5, 5), focal_px=20.0), (-1000.0, 1000.0), grid=(1, 1), dtype=dtype)


@case("motion/exposure-shorter-than-imu-interval", reference="analytic path end, px", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    rate, dur = 0.5, 1e-3  # 10 Hz log, exposure 1 ms between two samples
    fld = psf_field(constant_rate_log([0.0, rate, 0.0], rate_hz=10.0), camera(), (0.21, 0.21 + dur), grid=(1, 1), dtype=dtype)
    return Result(fld.kernels, abs(float(fld.paths[0, 0, -1, 0]) + FOCAL_PX * math.tan(rate * dur)), (fld.paths,))


@case("motion/exposure-zero-length", reference="delta kernel, max abs", bound=0.0, dtype_bound=0.0)
def _(dtype):
    fld = psf_field(constant_rate_log([0.3, 0.5, 0.0]), camera(), (0.21, 0.21), grid=(2, 3), dtype=dtype)
    return Result(fld.kernels, max_abs(fld.kernels, delta_kernel(fld.kernel_size).expand_as(fld.kernels)))


@case("motion/exposure-several-seconds", reference="analytic path end -f tan(w T), px", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    rate, dur = 0.002, 5.0  # a slow 5 s pan: 30 px
    fld = psf_field(constant_rate_log([0.0, rate, 0.0], duration=7.0), camera(), (1.0, 1.0 + dur), grid=(1, 1), dtype=dtype)
    return Result(fld.kernels, abs(float(fld.paths[0, 0, -1, 0]) + FOCAL_PX * math.tan(rate * dur)), (fld.paths,),
                  note=f"{fld.meta['samples']} samples")


@case("motion/exposure-several-seconds-handshake", reference="paths vs the same motion logged at 1 kHz, px", bound=0.05,
      dtype_bound=1e-6)
def _(dtype):
    cam = camera(focal_px=100.0)  # 3 s of shake at 100 px focal length: about 60 px
    t100 = np.arange(0, 4.0 + 1e-9, 0.01)
    t1k = np.arange(0, 4.0 + 1e-9, 0.001)
    a = psf_field(ImuLog(time=t100, gyro=smooth_rate(t100)), cam, (0.5, 3.5), grid=(2, 3), dtype=dtype)
    b = psf_field(ImuLog(time=t1k, gyro=smooth_rate(t1k)), cam, (0.5, 3.5), grid=(2, 3), dtype=dtype)
    return Result(a.kernels, max_abs(a.paths[..., -1, :], b.paths[..., -1, :]), (a.paths,),
                  note=f"blur {a.meta['max_displacement_px']:.0f} px, k = {a.kernel_size}")


def _linear_rate_log(rate_hz: float, a: float, b: float) -> ImuLog:
    t = np.arange(0.0, 1.0 + 1e-9, 1.0 / rate_hz)
    return ImuLog(time=t, gyro=np.stack([0 * t, a + b * t, 0 * t], axis=-1))


@case("motion/single-sample-in-exposure", reference="analytic path end (rate a + b t), px", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    a, b, (t0, t1) = 0.02, 0.05, (0.25, 0.35)  # 10 Hz: only the sample at 0.3 s lies inside
    fld = psf_field(_linear_rate_log(10.0, a, b), camera(), (t0, t1), grid=(1, 1), dtype=dtype)
    theta = a * (t1 - t0) + 0.5 * b * (t1**2 - t0**2)
    return Result(fld.kernels, abs(float(fld.paths[0, 0, -1, 0]) + FOCAL_PX * math.tan(theta)), (fld.paths,))


@case("motion/log-with-one-sample-instant", reference="delta kernel, max abs", bound=0.0)
def _(dtype):
    fld = psf_field(ImuLog(time=[0.5], gyro=[[0.0, 1.0, 0.0]]), camera(), (0.5, 0.5), grid=(2, 2), dtype=dtype)
    return Result(fld.kernels, max_abs(fld.kernels, delta_kernel(fld.kernel_size).expand_as(fld.kernels)))


@case("motion/log-with-one-sample-window", raises=ExposureError, match="not covered by the IMU log")
def _(dtype):
    psf_field(ImuLog(time=[0.5], gyro=[[0.0, 1.0, 0.0]]), camera(), (0.5, 0.51), grid=(2, 2), dtype=dtype)


@case("motion/duplicated-timestamps", raises=InputValueError, match=r"time\[2\] = 0.01 == time\[1\].*duplicated timestamp")
def _(dtype):
    ImuLog(time=[0.0, 0.01, 0.01, 0.02], gyro=np.zeros((4, 3)))


@case("motion/unsorted-timestamps", raises=InputValueError, match=r"time\[2\] = 0.01 < time\[1\] = 0.02.*unsorted")
def _(dtype):
    ImuLog(time=[0.0, 0.02, 0.01, 0.03], gyro=np.zeros((4, 3)))


@case("motion/duplicated-unsorted-repaired", reference="path vs the clean log, px", bound=1e-9,
      warns=TorchDeblurWarning, warn_match="sorted 1 out-of-order.*dropped 1 duplicated")
def _(dtype):
    t = np.arange(101) * 0.01
    w = smooth_rate(t)
    bad_t = np.concatenate([t[:50], [t[49]], t[51:52], t[50:51], t[52:]])  # a duplicate and a swap
    bad_w = np.concatenate([w[:50], [w[49]], w[51:52], w[50:51], w[52:]])
    fixed = ImuLog.sanitized(bad_t, bad_w)
    a = psf_field(fixed, camera(), (0.3, 0.7), grid=(2, 3), dtype=dtype)
    b = psf_field(ImuLog(time=t, gyro=w), camera(), (0.3, 0.7), grid=(2, 3), dtype=dtype)
    return Result(a.kernels, max_abs(a.paths, b.paths), (a.paths,))


@case("motion/jittered-timestamps", reference="paths vs the same motion logged regularly at 1 kHz, px", bound=2e-3,
      dtype_bound=1e-6)
def _(dtype):
    rng = np.random.default_rng(0)
    t = np.arange(101) * 0.01
    t[1:-1] += rng.uniform(-0.004, 0.004, 99)  # +-40 % of the interval
    dense = np.arange(1001) * 0.001
    a = psf_field(ImuLog(time=t, gyro=smooth_rate(t)), camera(), (0.3, 0.35), grid=(3, 4), dtype=dtype)
    b = psf_field(ImuLog(time=dense, gyro=smooth_rate(dense)), camera(), (0.3, 0.35), grid=(3, 4), dtype=dtype)
    return Result(a.kernels, max_abs(a.paths[..., -1, :], b.paths[..., -1, :]), (a.paths,),
                  note=f"blur {a.meta['max_displacement_px']:.1f} px")


def _gap_log() -> ImuLog:
    t = np.concatenate([np.arange(0, 50) * 0.01, 0.6 + np.arange(0, 41) * 0.01])  # 0.49 -> 0.6: a gap
    return ImuLog(time=t, gyro=np.tile([0.0, 0.05, 0.0], (t.size, 1)))


@case("motion/near-duplicate-timestamps", raises=InputValueError, match="spline could not be fitted.*near-duplicate")
def _(dtype):
    t = np.array([-3.0, -2.0, -1.0, -0.5, 0.0, 3.65e-299, 1.0])  # two samples 3.65e-299 s apart
    w = np.zeros((7, 3))
    w[5, 2] = 0.05
    psf_field(ImuLog(time=t, gyro=w), camera(), (-3.0, -2.9), grid=(1, 1), dtype=dtype)


@case("motion/homographies-at-one-instant-with-translation", reference="identity, max abs", bound=0.0)
def _(dtype):
    log = _biased_accel_log(1.0, 0.5)
    hs = homographies(log, camera(), [0.3, 0.3, 0.3], distance=2.0)
    return Result(hs, max_abs(hs, torch.eye(3, dtype=torch.float64).expand(3, 3, 3)))


@case("motion/gap-in-exposure", raises=ExposureError, match="crosses a gap in the IMU log from 0.49 s to 0.6 s")
def _(dtype):
    psf_field(_gap_log(), camera(), (0.4, 0.7), grid=(1, 1), dtype=dtype)


@case("motion/gap-beside-exposure", reference="analytic path end, px", bound=1e-6)
def _(dtype):
    fld = psf_field(_gap_log(), camera(), (0.62, 0.72), grid=(1, 1), dtype=dtype)
    return Result(fld.kernels, abs(float(fld.paths[0, 0, -1, 0]) + FOCAL_PX * math.tan(0.05 * 0.1)), (fld.paths,))


@case("motion/nan-gyro-sample", raises=InputValueError, match=r"`gyro` must be finite, got \[nan, 0, 0\] at index 3")
def _(dtype):
    w = np.zeros((6, 3))
    w[3, 0] = np.nan
    ImuLog(time=np.arange(6) * 0.01, gyro=w)


@case("motion/inf-accel-sample", raises=InputValueError, match=r"`accel` must be finite, got .*inf.* at index 2")
def _(dtype):
    a = np.tile([0.0, STANDARD_GRAVITY, 0.0], (6, 1))
    a[2, 1] = np.inf
    ImuLog(time=np.arange(6) * 0.01, gyro=np.zeros((6, 3)), accel=a)


def _csv_with_nan(folder: Path) -> Path:
    path = folder / "log.csv"
    rows = ["time,gyro_x,gyro_y,gyro_z"] + [f"{0.01 * i:.2f},0.0,0.1,0.0" for i in range(8)]
    rows[4] = "0.03,nan,0.1,0.0"
    path.write_text("\n".join(rows) + "\n")
    return path


@case("motion/nan-sample-in-file", raises=ImuFormatError, match=r"log.csv, line 5: non-finite gyro sample.*repair=True")
def _(dtype):
    with tempfile.TemporaryDirectory() as tmp:
        read_imu(_csv_with_nan(Path(tmp)))


@case("motion/nan-sample-in-file-repaired", reference="path vs analytic, px", bound=1e-6,
      warns=TorchDeblurWarning, warn_match="dropped 1 row")
def _(dtype):
    with tempfile.TemporaryDirectory() as tmp:
        log = read_imu(_csv_with_nan(Path(tmp)), repair=True)
    fld = psf_field(log, camera(), (0.01, 0.06), grid=(1, 1), dtype=dtype)
    return Result(fld.kernels, abs(float(fld.paths[0, 0, -1, 0]) + FOCAL_PX * math.tan(0.1 * 0.05)), (fld.paths,))


@case("motion/gyro-accel-different-clocks-and-rates", reference="translation path vs analytic -f c(T) / d, px", bound=1e-5,
      dtype_bound=1e-6)
def _(dtype):
    a0, a1, d = 0.4, 2.0, 2.0  # accel a0 + a1 t along x (m/s^2), scene at 2 m
    tg = np.arange(0.0, 1.0, 0.005)  # gyro 200 Hz from t = 0
    ta = 0.0013 + np.arange(0, 60) * 0.0213  # accelerometer 47 Hz, another start
    lin = np.stack([a0 + a1 * ta, 0 * ta, 0 * ta], axis=-1)
    grav = np.tile([0.0, 1.0, 0.0], (ta.size, 1))
    log = ImuLog.from_streams(gyro=(tg, np.zeros((tg.size, 3))), accel=(ta, lin + STANDARD_GRAVITY * grav), gravity=(ta, grav))
    t0, t1 = 0.2, 0.3
    fld = psf_field(log, camera(focal_px=300.0), (t0, t1), grid=(1, 1), distance=d, dtype=dtype)
    T = t1 - t0
    c = (a0 + a1 * t0) * T**2 / 2 + a1 * T**3 / 6  # at rest at t0
    return Result(fld.kernels, abs(float(fld.paths[0, 0, -1, 0]) + 300.0 * c / d), (fld.paths,),
                  note=f"{log.meta['alignment']['streams']['accel']['samples']} accel samples on {len(log)} gyro samples")


@case("motion/streams-do-not-overlap", raises=InputValueError, match="streams do not overlap in time.*one clock")
def _(dtype):
    tg = np.arange(0.0, 1.0, 0.005)
    ta = 5.0 + np.arange(0, 20) * 0.02
    ImuLog.from_streams(gyro=(tg, np.zeros((tg.size, 3))), accel=(ta, np.tile([0.0, STANDARD_GRAVITY, 0.0], (ta.size, 1))))


@case("motion/exposure-outside-log", raises=ExposureError, match=r"not covered by the IMU log.*ends 0.1 s after the last sample")
def _(dtype):
    psf_field(constant_rate_log([0.0, 0.1, 0.0]), camera(), (0.9, 1.1), grid=(1, 1), dtype=dtype)


@case("motion/exposure-reversed", raises=InputValueError, match="t_end >= t_start")
def _(dtype):
    psf_field(constant_rate_log([0.0, 0.1, 0.0]), camera(), (0.5, 0.4), grid=(1, 1), dtype=dtype)


def _biased_accel_log(T: float, bias: float, rate_hz: float = 200.0) -> ImuLog:
    t = np.arange(0.0, T + 0.5 / rate_hz, 1.0 / rate_hz)
    grav = np.tile([0.0, 1.0, 0.0], (t.size, 1))
    return ImuLog(time=t, gyro=np.zeros((t.size, 3)), accel=STANDARD_GRAVITY * grav + [bias, 0.0, 0.0], gravity=grav)


for _T in (0.1, 1.0, 5.0):

    @case(f"motion/accel-bias-drift-{_T:g}s", reference="c(T) vs b T^2 / 2 (relative)", bound=1e-9)
    def _(dtype, T=_T):
        bias = 0.02  # m/s^2, a typical phone accelerometer bias
        m = Motion(_biased_accel_log(T, bias), camera(), (0.0, T), translation=True)
        c = m.trajectory(np.array([0.0, T]), translation=True).positions[-1, 0]
        drift_px = FOCAL_PX * c / 2.0
        return Result(c, abs(c / (0.5 * bias * T**2) - 1),
                      note=f"bias 0.02 m/s^2: drift {c * 1e3:.3g} mm = {drift_px:.3g} px at 2 m (grows as T^2)")


@case("motion/accel-bias-drift-zero-mean-velocity", reference="max |c(t)| vs b T^2 / 8 (relative)", bound=1e-6)
def _(dtype):
    T, bias = 1.0, 0.02
    m = Motion(_biased_accel_log(T, bias), camera(), (0.0, T), translation=True)
    c = m.trajectory(np.linspace(0.0, T, 101), translation=True, initial_velocity="zero-mean").positions[:, 0]
    return Result(c, abs(np.abs(c).max() / (bias * T**2 / 8) - 1),
                  note="zero-mean velocity: 4x less than b T^2 / 2, back to 0 at T")


@case("motion/accel-noise-drift-growth", reference="|growth exponent - 1.5| of rms c(T), white noise", bound=0.25)
def _(dtype):
    sigma, rate_hz, seeds = 0.05, 200.0, 40
    rms_c = []
    for T in (0.5, 2.0):
        ends = []
        for seed in range(seeds):
            rng = np.random.default_rng(seed)
            log = _biased_accel_log(T, 0.0, rate_hz)
            acc = np.array(log.accel)
            acc[:, 0] += sigma * rng.standard_normal(acc.shape[0])
            log = ImuLog(time=log.time, gyro=log.gyro, accel=acc, gravity=log.gravity)
            m = Motion(log, camera(), (0.0, T), translation=True)
            ends.append(m.trajectory(np.array([0.0, T]), translation=True).positions[-1, 0])
        rms_c.append(float(np.sqrt(np.mean(np.square(ends)))))
    exponent = math.log(rms_c[1] / rms_c[0]) / math.log(4.0)
    predicted = [sigma * math.sqrt(1 / rate_hz / 3) * T**1.5 for T in (0.5, 2.0)]
    return Result(np.array(rms_c), abs(exponent - 1.5),
                  note=(f"noise 0.05 m/s^2 at 200 Hz: rms c = {rms_c[0] * 1e3:.2g} mm (0.5 s), {rms_c[1] * 1e3:.2g} mm (2 s), "
                        f"exponent {exponent:.2f}; sigma sqrt(dt/3) T^1.5 predicts {predicted[0] * 1e3:.2g}, "
                        f"{predicted[1] * 1e3:.2g} mm"))


# 0.6 s of an iPhone's linear acceleration along x (Sensor Logger, m/s^2, 100 Hz), on which
# FITPACK's smoothing spline with the seed's iPhone factor s = 0.0782 breaks down: it fits the
# samples but reaches 1.5e7 m/s^2 between them near the end
IPHONE_ACCEL_X = [
    24.105, 26.134, 28.744, 30.648, 31.852, 32.214, 30.403, 27.363, 24.268, 22.926, 22.153, 21.126, 20.638, 20.071,
    19.322, 19.188, 18.914, 18.267, 18.012, 18.429, 18.51, 18.319, 18.09, 17.523, 17.46, 17.398, 16.987, 15.834, 14.504,
    13.001, 10.876, 9.206, 8.22, 7.475, 6.849, 5.719, 3.837, 0.97, -1.169, -1.545, -0.945, -0.514, 0.244, 0.566,
    -0.031, -0.755, -2.229, -3.975, -8.68, -6.33, -1.573, -2.645, -0.97, 1.123, 1.934, 3.311, 4.053, 4.229, 4.295, 3.705,
]


@case("motion/smoothing-spline-breakdown", reference="paths vs the interpolating spline (s = 0), px", bound=1e-9,
      warns=TorchDeblurWarning, warn_match="smoothing spline .* broke down", dtype_bound=1e-6)
def _(dtype):
    n = len(IPHONE_ACCEL_X)
    t = np.arange(n) * 0.01
    grav = np.tile([0.0, 1.0, 0.0], (n, 1))
    accel = STANDARD_GRAVITY * grav + np.stack([np.array(IPHONE_ACCEL_X), 0 * t, 0 * t], axis=-1)
    log = ImuLog(time=t, gyro=np.zeros((n, 3)), accel=accel, gravity=grav)
    smooth = camera(focal_px=100.0, accel_smoothing=0.0782)
    a = psf_field(log, smooth, (0.045, 0.545), grid=(1, 1), distance=10.0, dtype=dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TorchDeblurWarning)
        b = psf_field(log, camera(focal_px=100.0), (0.045, 0.545), grid=(1, 1), distance=10.0, dtype=dtype)
    return Result(a.kernels, max_abs(a.paths, b.paths), (a.paths,),
                  note=f"blur {a.meta['max_displacement_px']:.1f} px (without the fallback the spline reaches 1.5e7 m/s^2)")


@case("motion/translation-through-scene-plane", raises=ProjectionError, match="behind the camera")
def _(dtype):
    t = np.linspace(0.0, 1.0, 101)
    grav = np.tile([0.0, 1.0, 0.0], (101, 1))
    log = ImuLog(time=t, gyro=np.zeros((101, 3)), accel=STANDARD_GRAVITY * grav + [0.0, 0.0, 50.0], gravity=grav)  # 6 m forward
    psf_field(log, camera(), (0.0, 0.5), grid=(1, 1), distance=1.0, dtype=dtype)


@case("motion/homographies-behind-camera-displacements", raises=ProjectionError, match="behind the camera")
def _(dtype):
    hs = homographies(constant_rate_log([0.0, 10.0, 0.0]), camera(), np.linspace(0.1, 0.4, 7))
    displacements(hs, torch.tensor([[26.0, 18.0]], dtype=torch.float64))


@case("motion/homographies-behind-camera-projective-blur", raises=ProjectionError, match="behind the camera")
def _(dtype):
    hs = homographies(constant_rate_log([0.0, 10.0, 0.0]), camera(), np.linspace(0.1, 0.4, 7))
    projective_blur(tiled_photo(dtype=dtype), hs)


# ----------------------------------------------------------------------------------------------
# PSFs
# ----------------------------------------------------------------------------------------------


@case("psf/no-motion-delta-field", reference="delta kernels, max abs", bound=0.0)
def _(dtype):
    fld = psf_field(constant_rate_log([0.0, 0.0, 0.0]), camera(), (0.2, 0.3), grid=(3, 4), dtype=dtype)
    return Result(fld.kernels, max_abs(fld.kernels, delta_kernel(fld.kernel_size).expand_as(fld.kernels)))


@case("psf/no-motion-blur-returns-input", reference="the input, max abs", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    fld = PSFField.from_kernels(delta_kernel(3).to(dtype).expand(3, 4, 3, 3), (H, W))
    x = tiled_photo(dtype=dtype)
    return Result(blur(x, fld), max_abs(blur(x, fld), x))


@case("psf/larger-than-image", reference="scipy.ndimage.convolve (mirror), max abs", bound=1e-5, dtype_bound=1e-5)
def _(dtype):
    k = asym_kernel(61)  # 61 x 61 on a 37 x 53 image
    x = tiled_photo(dtype=dtype)
    y = blur(x, PSFField.from_kernels(k.to(dtype), (H, W)))
    return Result(y, max_abs(y, ndi_convolve(x, k)))


@case("psf/larger-than-its-region", reference="SciPy sum of windowed convolutions (EFF), max abs", bound=1e-5,
      dtype_bound=1e-5)
def _(dtype):
    k = asym_kernel(25, lead=(3, 4))  # 25 x 25 on 12 x 13 px cells, each cell its own PSF
    for i in range(3):
        for j in range(4):
            k[i, j] = torch.rot90(k[i, j], (i + j) % 4)
    x = tiled_photo(dtype=dtype)
    y = blur(x, PSFField.from_kernels(k.to(dtype), (H, W)))
    return Result(y, max_abs(y[0, 0], eff_reference(x[0, 0], k)))


@case("psf/psf_field-larger-than-image", reference="analytic path end, px", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    rate, dur = 0.5, 0.05  # 75 px of pan on a 37 x 53 image
    fld = psf_field(constant_rate_log([0.0, rate, 0.0]), camera(), (0.2, 0.2 + dur), grid=(3, 4), dtype=dtype)
    centre = psf_field(constant_rate_log([0.0, rate, 0.0]), camera(), (0.2, 0.2 + dur), grid=(1, 1), dtype=dtype)
    y = blur(tiled_photo(dtype=dtype), fld)
    return Result(fld.kernels, abs(float(centre.paths[0, 0, -1, 0]) + FOCAL_PX * math.tan(rate * dur)), (y,),
                  note=f"k = {fld.kernel_size} on a {H} x {W} image")


@case("psf/box-blur", reference="scipy.ndimage.convolve (mirror), max abs", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    k = torch.full((7, 7), 1 / 49, dtype=torch.float64)  # its transfer function has exact zeros
    x = tiled_photo(dtype=dtype)
    y = blur(x, PSFField.from_kernels(k.to(dtype), (H, W)))
    return Result(y, max_abs(y, ndi_convolve(x, k)))


@case("psf/not-summing-to-1", reference="blur of a constant vs sum(k) * constant, max abs", bound=1e-6,
      warns=TorchDeblurWarning, warn_match="do not sum to 1.*normalize=True")
def _(dtype):
    k = 2.0 * asym_kernel(5)
    fld = PSFField.from_kernels(k.to(dtype), (H, W))
    y = blur(torch.full((1, 1, H, W), 0.25, dtype=dtype), fld)
    return Result(y, max_abs(y, torch.full_like(y, 0.5, dtype=torch.float64)))


@case("psf/not-summing-to-1-normalised", reference="kernel sums vs 1, max abs", bound=1e-6)
def _(dtype):
    fld = PSFField.from_kernels((3.0 * asym_kernel(5, lead=(2, 2))).to(dtype), (H, W), normalize=True)
    return Result(fld.kernels, max_abs(fld.kernels.sum((-2, -1)), torch.ones(2, 2)))


@case("psf/negative-entries", raises=InputValueError, match="`kernels` must be non-negative")
def _(dtype):
    PSFField.from_kernels((asym_kernel(5) - 0.01).to(dtype), (H, W))


@case("psf/nan-entries", raises=InputValueError, match="`kernels` must be finite, got 1 NaN/Inf")
def _(dtype):
    k = asym_kernel(5).to(dtype)
    k[1, 2] = math.nan
    PSFField.from_kernels(k, (H, W))


@case("psf/all-zero", raises=InputValueError, match="all-zero kernel")
def _(dtype):
    PSFField.from_kernels(torch.zeros(5, 5, dtype=dtype), (H, W))


@case("psf/even-sized-kernel", reference="scipy.ndimage.convolve (same centre k // 2), max abs", bound=1e-6,
      dtype_bound=1e-6)
def _(dtype):
    k = asym_kernel(8)[:4, :4]
    k = normalised(k + 0.01 * torch.arange(16, dtype=torch.float64).reshape(4, 4))
    x = tiled_photo(dtype=dtype)
    fld = PSFField.from_kernels(k.to(dtype), (H, W))
    y = blur(x, fld)
    return Result(y, max_abs(y, ndi_convolve(x, k)), note=f"padded to k = {fld.kernel_size}")


@case("psf/even-sized-kernel-in-PSFField", raises=ShapeError, match="odd size k.*from_kernels")
def _(dtype):
    PSFField(torch.full((1, 1, 4, 4), 1 / 16, dtype=dtype), (H, W))


@case("psf/even-kernel_size-in-rasterize", raises=InputValueError, match="`kernel_size` must be odd")
def _(dtype):
    rasterize(torch.zeros(1, 3, 2, dtype=torch.float64), kernel_size=4)


@case("psf/nan-weights-in-rasterize", raises=InputValueError, match="`weights` must be finite")
def _(dtype):
    rasterize(torch.zeros(1, 3, 2, dtype=torch.float64), torch.tensor([1.0, math.nan, 1.0], dtype=torch.float64))


@case("psf/rasterize-weights-of-another-length", raises=ShapeError, match=r"`weights` must have shape \(S,\) = \(3,\)")
def _(dtype):
    rasterize(torch.zeros(1, 3, 2, dtype=torch.float64), torch.ones(2, dtype=torch.float64))


@case("psf/rasterize-complex-paths", raises=InputTypeError, match="real.*complex")
def _(dtype):
    rasterize(torch.zeros(1, 3, 2, dtype=torch.complex64))


@case("psf/rasterize-no-path-point", raises=InputValueError, match=r"at least one path point \(S >= 1\)")
def _(dtype):
    rasterize(torch.zeros(2, 0, 2, dtype=torch.float64))


# ----------------------------------------------------------------------------------------------
# images (forward model)
# ----------------------------------------------------------------------------------------------


def _field(dtype=torch.float64, k: int = 5, grid=(3, 4), size=(H, W), seed: int = 0) -> PSFField:
    ker = asym_kernel(k, seed=seed, lead=grid)
    return PSFField.from_kernels(ker.to(dtype), size)


def eff_constant_bound(field: PSFField) -> float:
    """How far the blur of a constant image may leave the constant, relative to it.

    The windows weight the input (``b = sum_ij K_ij * (w_ij . x)``), so for ``x = 1`` the output
    is ``1 - sum_ij grad(w_ij) . mu_ij`` where the window is linear over a kernel (``mu_ij`` the
    kernel's centroid): with hat windows, ``|b - 1| <= 2 (gh / H + gw / W) max |mu_ij - mu_kl|``
    (the slopes of the ramps times the spread of the centroids). Neighbouring PSFs with the
    same centroid keep a constant image constant; a uniform field always does.
    """
    ker = field.kernels.double().reshape(-1, field.kernel_size, field.kernel_size)
    idx = torch.arange(field.kernel_size, dtype=torch.float64) - field.kernel_size // 2
    mu = torch.stack([(ker.sum(-2) * idx).sum(-1), (ker.sum(-1) * idx).sum(-1)], -1)
    spread = float((mu[:, None] - mu[None]).norm(dim=-1).max())
    (h, w), (gh, gw) = field.image_size, field.grid
    return 2 * (gh / h + gw / w) * spread + 4 * torch.finfo(field.kernels.dtype).eps


@case("image/clipped-highlights", reference="excursion outside [0, 1] / EFF constant bound", bound=1.0, dtype_bound=1e-5)
def _(dtype):
    x = (1.6 * tiled_photo(dtype=torch.float64)).clamp(max=1.0).to(dtype)  # a quarter of the pixels at 1
    fld = _field(dtype)
    y = blur(x, fld)
    excursion = max(float(y.max()) - 1.0, -float(y.min()), 0.0)
    return Result(y, excursion / eff_constant_bound(fld),
                  note=f"{float((x == 1).double().mean()) * 100:.0f} % of pixels clipped, excursion {excursion:.2g}")


@case("image/all-black", reference="0, max abs", bound=0.0, dtype_bound=0.0)
def _(dtype):
    y = blur(torch.zeros(1, 3, H, W, dtype=dtype), _field(dtype))
    return Result(y, float(y.abs().max()))


@case("image/all-white", reference="|b - 1| / EFF constant bound", bound=1.0, dtype_bound=1e-6)
def _(dtype):
    fld = _field(dtype)
    y = blur(torch.ones(1, 3, H, W, dtype=dtype), fld)
    dev = max_abs(y, torch.ones_like(y))
    return Result(y, dev / eff_constant_bound(fld), note=f"|b - 1| up to {dev:.2g} (the PSFs' centroids differ)")


@case("image/all-white-uniform-field", reference="1, max abs", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    y = blur(torch.ones(1, 3, H, W, dtype=dtype), PSFField.from_kernels(asym_kernel(9).to(dtype), (H, W)))
    return Result(y, max_abs(y, torch.ones_like(y)))


@case("image/1x1", reference="the pixel (reflect border), max abs", bound=1e-6, dtype_bound=1e-7)
def _(dtype):
    x = torch.full((1, 1), 0.3, dtype=dtype)
    y = blur(x, _field(dtype, k=7, grid=(1, 1), size=(1, 1)))
    return Result(y, max_abs(y, x))


@case("image/1x1-grid-3x4", reference="|b - x| / (x EFF constant bound)", bound=1.0, dtype_bound=1e-7)
def _(dtype):
    x = torch.full((1, 1), 0.3, dtype=dtype)
    fld = _field(dtype, k=7, size=(1, 1))  # 12 cells on one pixel
    y = blur(x, fld)
    return Result(y, max_abs(y, x) / (0.3 * eff_constant_bound(fld)))


@case("image/1xN", reference="scipy.ndimage.convolve (mirror), max abs", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    k = asym_kernel(5)
    x = tiled_photo(1, W, dtype)
    y = blur(x, PSFField.from_kernels(k.to(dtype), (1, W)))
    return Result(y, max_abs(y, ndi_convolve(x, k)))


@case("image/Nx1", reference="scipy.ndimage.convolve (mirror), max abs", bound=1e-6, dtype_bound=1e-6)
def _(dtype):
    k = asym_kernel(5)
    x = tiled_photo(H, 1, dtype)
    y = blur(x, PSFField.from_kernels(k.to(dtype), (H, 1)))
    return Result(y, max_abs(y, ndi_convolve(x, k)))


@case("image/1x1-psf_field", reference="kernel sums vs 1, max abs", bound=1e-6)
def _(dtype):
    fld = psf_field(constant_rate_log([0.0, 0.5, 0.0]), camera((1, 1)), (0.2, 0.21), grid=(1, 1), dtype=dtype)
    y = blur(torch.full((1, 1), 0.7, dtype=dtype), fld)
    return Result(fld.kernels, max_abs(fld.kernels.sum((-2, -1)), torch.ones(1, 1)), (y,), note=f"k = {fld.kernel_size}")


@case("image/uint8", raises=InputTypeError, match=r"floating-point.*got dtype torch.uint8.*x.float\(\) / 255")
def _(dtype):
    blur(torch.zeros(1, 1, H, W, dtype=torch.uint8), _field())


@case("image/nan-pixel", raises=InputValueError, match="`image` must be finite, got 1 NaN/Inf")
def _(dtype):
    x = tiled_photo(dtype=dtype)
    x[0, 0, 3, 4] = math.nan
    blur(x, _field(dtype))


# half-precision images: (name, image dtype, kernel dtype, reference, bound)
for _name, _image, _kernel, _ref, _bound in (
    ("float16", torch.float16, torch.float16, "float64 run (float16 output, float32 compute), max abs", 2e-3),
    ("bfloat16", torch.bfloat16, torch.float32, "float64 run, max abs", 1e-2),
):

    @case(f"image/{_name}", reference=_ref, bound=_bound)
    def _(dtype, image_dtype=_image, kernel_dtype=_kernel):
        x = tiled_photo(dtype=torch.float64)
        y = blur(x.to(image_dtype), _field(kernel_dtype))
        if y.dtype != image_dtype:
            raise AssertionError(f"{image_dtype} in, {y.dtype} out")
        return Result(y, max_abs(y, blur(x, _field())))


@case("image/float64", reference="SciPy EFF reference, max abs", bound=1e-12)
def _(dtype):
    x = tiled_photo(dtype=torch.float64)
    fld = _field(torch.float64, k=9)
    y = blur(x, fld)
    return Result(y, max_abs(y[0, 0], eff_reference(x[0, 0], fld.kernels)))


@case("image/non-contiguous", reference="the contiguous input's result, max abs", bound=0.0, dtype_bound=1e-6)
def _(dtype):
    x = tiled_photo(W, H, dtype, channels=2).transpose(-1, -2)  # (1, 2, H, W), strides swapped
    if x.is_contiguous():
        raise AssertionError("input should be non-contiguous")
    fld = _field(dtype)
    return Result(blur(x, fld), max_abs(blur(x, fld), blur(x.contiguous(), fld)))


@case("image/strided-slice", reference="the contiguous input's result, max abs", bound=0.0, dtype_bound=1e-6)
def _(dtype):
    big = tiled_photo(2 * H, 2 * W, dtype, channels=3)
    x = big[:, ::2, ::2, ::2]  # (1, 2, H, W), every other channel, row and column
    fld = _field(dtype)
    return Result(blur(x, fld), max_abs(blur(x, fld), blur(x.contiguous(), fld)))


@case("image/channels-last", reference="the contiguous input's result, max abs", bound=0.0, dtype_bound=1e-6)
def _(dtype):
    x = tiled_photo(dtype=dtype, channels=3, batch=2).contiguous(memory_format=torch.channels_last)
    fld = _field(dtype)
    return Result(blur(x, fld), max_abs(blur(x, fld), blur(x.contiguous(), fld)))


@case("image/batch-mixing-fields", reference="each image with its own field alone, max abs", bound=0.0, dtype_bound=1e-6)
def _(dtype):
    x = tiled_photo(dtype=dtype, channels=2, batch=3)
    ker = torch.stack([asym_kernel(k, seed=s, lead=(3, 4)) for k, s in ((5, 0), (5, 1), (5, 2))]).to(dtype)
    ker[1] = torch.flip(ker[1], (-1,))
    y = blur(x, PSFField(ker, (H, W)))
    err = max(max_abs(y[i], blur(x[i:i + 1], PSFField(ker[i], (H, W)))[0]) for i in range(3))
    return Result(y, err)


@case("image/batch-field-size-mismatch", raises=ShapeError, match="batch of 2 fields.*batch of 3 images")
def _(dtype):
    ker = asym_kernel(5, lead=(2, 3, 4)).to(dtype)
    blur(tiled_photo(dtype=dtype, batch=3), PSFField(ker, (H, W)))


@case("image/field-for-another-size", raises=ShapeError, match=r"built for image_size \(H, W\) = \(37, 53\)")
def _(dtype):
    blur(tiled_photo(53, 37, dtype), _field(dtype))


# ----------------------------------------------------------------------------------------------
# deconvolution (fields through torchdeblur.pipeline.deblur)
# ----------------------------------------------------------------------------------------------

METHODS = tuple(DECONV_METHODS)


# Monte-Carlo methods (Gibbs samplers): their estimate carries sampling noise of a few 1e-4 on
# a flat image and a few 1e-2 between runs that draw other samples (another dtype, layout or
# batch composition); on a box blur (exact zeros in the transfer function) the noise-free input
# drives the noise precision up and both samplers (ours and scikit-image's) end at 1.72x the
# blurred image's error: the method's own behaviour, bounded here, not hidden.
MONTE_CARLO = ("unsupervised_wiener", "unsupervised_wiener_skimage")
FIELD_OPTIONS = {"unsupervised_wiener": {"generator": 0}, "unsupervised_wiener_skimage": {"rng": 0}}
XFAIL_FIELD: dict = {}


def deblur(blurred, field, method):
    return pipeline_deblur(blurred, field, method=method, options=FIELD_OPTIONS.get(method))


def _blurred(dtype, k: torch.Tensor, size=(H, W), **kw):
    x = tiled_photo(*size, dtype=torch.float64, **kw)
    fld64 = PSFField.from_kernels(k, size)
    b = blur(x, fld64)
    return x.to(dtype), b.to(dtype), PSFField.from_kernels(k.to(dtype), size)


def _restoration(dtype, k: torch.Tensor, m: str, size=(H, W), single: bool = False) -> Result:
    """Restore (method ``m``) a scene blurred by ``k``: as a field through :func:`deblur`, or with
    ``single`` by the single-PSF deconvolver itself. Error: RMS vs sharp / RMS(blurred - sharp)."""
    if single:
        x, b, psf = _blurred_single(dtype, k, size)
        y = deconvolve(b, psf, m)
    else:
        x, b, fld = _blurred(dtype, k, size)
        y = deblur(b, fld, m)
    return Result(y, rms(y, x) / rms(b, x))


def _memory_layouts(run, b: torch.Tensor) -> Result:
    """``run`` on ``b`` as it is, channels-last and non-contiguous: the largest difference from the first."""
    ref = run(b)
    cl = run(b.contiguous(memory_format=torch.channels_last))
    nc = run(b.transpose(-1, -2).contiguous().transpose(-1, -2))
    return Result(ref, max(max_abs(cl, ref), max_abs(nc, ref)))


def _field_case(name: str, m: str, **kwargs):
    """``case`` for the field method ``m`` through :func:`torchdeblur.pipeline.deblur`."""
    return case(f"deconv/{m}/{name}", xfail=XFAIL_FIELD.get((m, name), ""), **kwargs)


for _m in METHODS:
    _mc = _m in MONTE_CARLO
    _dt = 0.15 if _mc else 1e-2  # float32 vs float64
    _same = 0.15 if _mc else None  # two runs that should agree

    @_field_case("no-motion-returns-input", _m, reference="the input, max abs", bound=1e-5, dtype_bound=1e-5)
    def _(dtype, m=_m):
        x = tiled_photo(dtype=dtype)
        y = deblur(x, PSFField.from_kernels(delta_kernel(3).to(dtype).expand(3, 4, 3, 3), (H, W)), m)
        return Result(y, max_abs(y, x))

    for _name, _kernel, _bound in (
        ("box-blur", lambda: torch.full((7, 7), 1 / 49, dtype=torch.float64), 2.0 if _mc else 1.2),
        ("psf-larger-than-image", lambda: asym_kernel(61), 1.5),
        ("psf-larger-than-its-region", lambda: asym_kernel(25, lead=(3, 4)), 1.0),
        ("noise-free", lambda: asym_kernel(9), 1.0),
    ):
        @_field_case(_name, _m, reference="RMS vs sharp / RMS(blurred - sharp)", bound=_bound, dtype_bound=_dt)
        def _(dtype, m=_m, kernel=_kernel):
            return _restoration(dtype, kernel(), m)

    @_field_case("clipped-highlights", _m, reference="RMS vs sharp (clipped scene) / RMS(blurred - sharp)", bound=1.5,
                 dtype_bound=_dt)
    def _(dtype, m=_m):
        sharp = (1.6 * tiled_photo()).clamp(max=1.0)
        k = asym_kernel(9)
        b = (1.3 * blur(sharp, PSFField.from_kernels(k, (H, W)))).clamp(max=1.0)  # saturated after the blur too
        y = deblur(b.to(dtype), PSFField.from_kernels(k.to(dtype), (H, W)), m)
        return Result(y, rms(y, sharp) / rms(b, sharp))

    @_field_case("all-black", _m, reference="0, max abs" + (" (Monte-Carlo noise)" if _mc else ""),
                 bound=1e-3 if _mc else 1e-6, dtype_bound=1e-3 if _mc else 1e-6)
    def _(dtype, m=_m):
        y = deblur(torch.zeros(1, 1, H, W, dtype=dtype), _field(dtype), m)
        return Result(y, float(y.abs().max()))

    @_field_case("all-white", _m, reference="|y - 1| / EFF constant bound (the forward model's own deviation)",
                 bound=1.5, dtype_bound=1e-3)
    def _(dtype, m=_m):
        fld = _field(dtype)
        y = deblur(torch.ones(1, 1, H, W, dtype=dtype), fld, m)
        dev = max_abs(y, torch.ones_like(y))
        return Result(y, dev / eff_constant_bound(fld), note=f"|y - 1| up to {dev:.2g}")

    @_field_case("1x1", _m, reference="the pixel, max abs", bound=1e-3 if _mc else 1e-4)
    def _(dtype, m=_m):
        x = torch.full((1, 1), 0.3, dtype=dtype)
        y = deblur(x, _field(dtype, k=5, size=(1, 1)), m)
        return Result(y, max_abs(y, x))

    @_field_case("1xN", _m, reference="RMS vs sharp / RMS(blurred - sharp)", bound=1.5)
    def _(dtype, m=_m):
        return _restoration(dtype, asym_kernel(5), m, size=(1, W))

    @_field_case("uint8", _m, raises=InputTypeError, match=r"uint8.*x.float\(\) / 255")
    def _(dtype, m=_m):
        deblur(torch.zeros(1, 1, H, W, dtype=torch.uint8), _field(), m)

    @_field_case("float16", _m, reference="float32 run, max abs", bound=0.15 if _mc else 2e-2)
    def _(dtype, m=_m):
        x, b, fld = _blurred(torch.float32, asym_kernel(5))
        y16 = deblur(b.half(), PSFField.from_kernels(asym_kernel(5).half(), (H, W)), m)
        if y16.dtype != torch.float16:
            raise AssertionError(f"float16 in, {y16.dtype} out")
        return Result(y16, max_abs(y16, deblur(b, fld, m)))

    @_field_case("non-contiguous-and-channels-last", _m, reference="the contiguous input's result, max abs",
                 bound=_same or 1e-6, dtype_bound=_dt)
    def _(dtype, m=_m):
        x, b, fld = _blurred(dtype, asym_kernel(5), channels=3, batch=2)
        return _memory_layouts(lambda y: deblur(y, fld, m), b)

    @_field_case("batch-mixing-fields", _m, reference="each image with its own field alone, max abs",
                 bound=_same or 1e-5, dtype_bound=_dt)
    def _(dtype, m=_m):
        ker = torch.stack([asym_kernel(5, seed=s, lead=(3, 4)) for s in range(2)])
        ker[1] = torch.flip(ker[1], (-1,))
        x = tiled_photo(dtype=torch.float64, batch=2)
        b = blur(x, PSFField(ker, (H, W))).to(dtype)
        y = deblur(b, PSFField(ker.to(dtype), (H, W)), m)
        err = max(max_abs(y[i], deblur(b[i:i + 1], PSFField(ker[i].to(dtype), (H, W)), m)[0]) for i in range(2))
        return Result(y, err)


# single-PSF deconvolvers: name -> (function, options)
SINGLE_PSF = {
    "wiener": (wiener, {}),
    "richardson_lucy": (richardson_lucy, {}),
    "unsupervised_wiener": (unsupervised_wiener, {"generator": 0}),
    "hyper_laplacian": (hyper_laplacian, {}),
}


def deconvolve(image, psf, method):
    """``SINGLE_PSF[method](image, psf)``: one PSF ``(kh, kw)`` for the whole image."""
    fn, options = SINGLE_PSF[method]
    return fn(image, psf, **options)


def _blurred_single(dtype, k: torch.Tensor, size=(H, W), mode: str = "mirror", **kw):
    x = tiled_photo(*size, dtype=torch.float64, **kw)
    return x.to(dtype), ndi_convolve(x, k, mode).to(dtype), k.to(dtype)


_MC = "unsupervised_wiener"  # Monte-Carlo, see MONTE_CARLO
XFAIL_SINGLE: dict = {}


def _single(name: str, m: str, **kwargs):
    """``case`` for the single-PSF method ``m``, with its known failure if any."""
    return case(f"deconv-psf/{m}/{name}", xfail=XFAIL_SINGLE.get((m, name), ""), **kwargs)


for _m in SINGLE_PSF:
    _mc = _m == _MC
    _dt = 0.15 if _mc else 2e-2

    @_single("no-motion-returns-input", _m, reference="the input, max abs", bound=1e-5, dtype_bound=1e-5)
    def _(dtype, m=_m):
        x = tiled_photo(dtype=dtype)
        y = deconvolve(x, delta_kernel(5).to(dtype), m)
        return Result(y, max_abs(y, x))

    @_single("noise-free", _m, reference="RMS vs sharp / RMS(blurred - sharp)", bound=1.0, dtype_bound=_dt)
    def _(dtype, m=_m):
        return _restoration(dtype, asym_kernel(9), m, single=True)

    @_single("box-blur", _m, reference="RMS vs sharp / RMS(blurred - sharp)" + (
        " (scikit-image's sampler: 1.72, the method's own)" if _mc else ""), bound=2.0 if _mc else 1.2, dtype_bound=_dt)
    def _(dtype, m=_m):
        return _restoration(dtype, torch.full((7, 7), 1 / 49, dtype=torch.float64), m, single=True)

    @_single("psf-larger-than-image", _m, reference="RMS vs sharp / RMS(blurred - sharp)", bound=1.5, dtype_bound=_dt)
    def _(dtype, m=_m):
        return _restoration(dtype, asym_kernel(61), m, single=True)

    _even = dict(raises=ShapeError, match="odd size") if _m == "hyper_laplacian" else dict(
        reference="RMS vs sharp / RMS(blurred - sharp)", bound=1.0, dtype_bound=_dt)

    @_single("even-sized-psf", _m, **_even)
    def _(dtype, m=_m):
        return _restoration(dtype, normalised(asym_kernel(8)[:6, :6] + 0.01), m, single=True)

    @_single("clipped-highlights", _m, reference="RMS vs sharp (clipped scene) / RMS(blurred - sharp)", bound=1.5,
             dtype_bound=_dt)
    def _(dtype, m=_m):
        sharp = (1.6 * tiled_photo()).clamp(max=1.0)
        k = asym_kernel(9)
        b = (1.3 * ndi_convolve(sharp, k)).clamp(max=1.0)
        y = deconvolve(b.to(dtype), k.to(dtype), m)
        return Result(y, rms(y, sharp) / rms(b, sharp))

    @_single("all-black", _m, reference="0, max abs" + (" (Monte-Carlo noise)" if _mc else ""),
             bound=1e-3 if _mc else 1e-6, dtype_bound=1e-3 if _mc else 1e-6)
    def _(dtype, m=_m):
        y = deconvolve(torch.zeros(1, 1, H, W, dtype=dtype), asym_kernel(5).to(dtype), m)
        return Result(y, float(y.abs().max()))

    @_single("all-white", _m, reference="1, max abs", bound=1e-3, dtype_bound=1e-3)
    def _(dtype, m=_m):
        y = deconvolve(torch.ones(1, 1, H, W, dtype=dtype), asym_kernel(5).to(dtype), m)
        return Result(y, max_abs(y, torch.ones_like(y)))

    @_single("1x1", _m, reference="the pixel, max abs", bound=1e-3 if _mc else 1e-4)
    def _(dtype, m=_m):
        x = torch.full((1, 1), 0.3, dtype=dtype)
        y = deconvolve(x, asym_kernel(5).to(dtype), m)
        return Result(y, max_abs(y, x))

    @_single("1xN", _m, reference="RMS vs sharp / RMS(blurred - sharp)", bound=1.5)
    def _(dtype, m=_m):
        return _restoration(dtype, asym_kernel(5), m, size=(1, W), single=True)

    @_single("uint8", _m, raises=InputTypeError, match=r"uint8.*x.float\(\) / 255")
    def _(dtype, m=_m):
        deconvolve(torch.zeros(1, 1, H, W, dtype=torch.uint8), asym_kernel(5).float(), m)

    @_single("nan-pixel", _m, raises=InputValueError, match="must be finite")
    def _(dtype, m=_m):
        x = tiled_photo(dtype=dtype)
        x[0, 0, 2, 2] = math.nan
        deconvolve(x, asym_kernel(5).to(dtype), m)

    @_single("nan-psf", _m, raises=InputValueError, match="must be finite")
    def _(dtype, m=_m):
        k = asym_kernel(5).to(dtype)
        k[0, 0] = math.nan
        deconvolve(tiled_photo(dtype=dtype), k, m)

    @_single("negative-psf", _m, raises=InputValueError, match="non-negative")
    def _(dtype, m=_m):
        deconvolve(tiled_photo(dtype=dtype), (asym_kernel(5) - 0.01).to(dtype), m)

    @_single("float16", _m, reference="float32 run, max abs", bound=0.15 if _mc else 2e-2)
    def _(dtype, m=_m):
        x, b, k = _blurred_single(torch.float32, asym_kernel(5))
        y16 = deconvolve(b.half(), k.half(), m)
        if y16.dtype != torch.float16:
            raise AssertionError(f"float16 in, {y16.dtype} out")
        return Result(y16, max_abs(y16, deconvolve(b, k, m)))

    @_single("non-contiguous-and-channels-last", _m, reference="the contiguous input's result, max abs", bound=1e-6,
             dtype_bound=_dt)
    def _(dtype, m=_m):
        x, b, k = _blurred_single(dtype, asym_kernel(5), channels=3, batch=2)
        return _memory_layouts(lambda y: deconvolve(y, k, m), b)


@case("deconv-psf/unsupervised_wiener/noise-free-circular", reference="RMS vs sharp / RMS(blurred - sharp)", bound=1.0)
def _(dtype):
    # an exactly periodic, noise-free blur: scikit-image's noise precision grows until it overflows (NaN)
    x, b, k = _blurred_single(dtype, asym_kernel(9), mode="wrap")
    y, chains = unsupervised_wiener(b, k, border="circular", generator=0, return_chains=True)
    return Result(y, rms(y, x) / rms(b, x), (chains["noise"],),
                  note=f"noise precision reaches {float(chains['noise'].max()):.3g} (bounded)")


@case("deconv-psf/unsupervised_wiener/noise-free-vs-scikit-image", reference="RMS vs unsupervised_wiener_skimage",
      bound=0.02)
def _(dtype):
    x, b, k = _blurred_single(torch.float64, asym_kernel(9))
    ours = unsupervised_wiener(b, k, generator=0)
    ref = unsupervised_wiener_skimage(b, k, rng=0)
    return Result(ours, rms(ours, ref), note=f"RMS vs sharp: ours {rms(ours, x):.3g}, scikit-image {rms(ref, x):.3g}")


# ----------------------------------------------------------------------------------------------
# running a case
# ----------------------------------------------------------------------------------------------


def finite(x) -> bool:
    if isinstance(x, torch.Tensor):
        return bool(torch.isfinite(x).all()) if x.is_floating_point() else True
    arr = np.asarray(x)
    return bool(np.isfinite(arr).all()) if np.issubdtype(arr.dtype, np.inexact) else True


def float_difference(a, b) -> float:
    """``max |a - b|`` of two runs' outputs (float64)."""
    return max_abs(torch.as_tensor(a).double() if not isinstance(a, torch.Tensor) else a,
                   torch.as_tensor(b).double() if not isinstance(b, torch.Tensor) else b)


@dataclass
class Outcome:
    """What one run of a case gave (for the report)."""

    case: Case
    status: str  # "ok", "FAIL", "xfail"
    outcome: str  # "finite", "ExposureError: ..."
    error: Optional[float] = None
    dtype_diff: Optional[float] = None
    seconds: float = 0.0
    warnings: List[str] = dc_field(default_factory=list)
    note: str = ""


def _call(run, dtype):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        return run(dtype)


def execute(c: Case) -> Outcome:
    """Run a case (float32, and float64 where ``dtype_bound`` is set) and judge it."""
    start = time.perf_counter()
    problems = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = c.run(torch.float32)
            exc = None
        except Exception as error:  # noqa: BLE001 (reported, not raised)
            exc, tb = error, traceback.format_exc()
    seconds = time.perf_counter() - start
    texts = [str(w.message) for w in caught if issubclass(w.category, TorchDeblurWarning)]
    if exc is not None:
        msg = f"{type(exc).__name__}: {exc}"
        if c.raises is None:
            problems.append("unexpected error")
            if not isinstance(exc, TorchDeblurError):
                msg += " [" + " / ".join(line.strip() for line in tb.strip().splitlines()[-3:-1]) + "]"
        elif not isinstance(exc, c.raises) or not re.search(c.match, str(exc)):
            problems.append(f"expected {c.raises.__name__} matching {c.match!r}")
        if texts and c.warns is None:
            problems.append("unexpected warning before the error: " + "; ".join(texts))
        status = "ok" if not problems else ("xfail" if c.xfail else "FAIL")
        return Outcome(c, status, msg + ("" if not problems else f" ({'; '.join(problems)})"), seconds=seconds)
    if c.raises is not None:
        problems.append(f"expected {c.raises.__name__}, got a result")
    if c.warns is not None and not any(re.search(c.warn_match, t) for t in texts):
        problems.append(f"expected a warning matching {c.warn_match!r}")
    if c.warns is None and texts:
        problems.append("unexpected warning")
    error = dtype_diff = None
    if isinstance(result, Result):
        if not all(finite(v) for v in (result.output, *result.extra)):
            problems.append("NaN/Inf in the output")
        error = float(result.error)
        if c.bound is not None and not error <= c.bound:
            problems.append(f"error {error:.3g} > bound {c.bound:.3g}")
        if c.dtype_bound is not None:
            try:
                r64 = _call(c.run, torch.float64)
                dtype_diff = float_difference(result.output, r64.output)
                if not dtype_diff <= c.dtype_bound:
                    problems.append(f"float32 vs float64 {dtype_diff:.3g} > {c.dtype_bound:.3g}")
            except Exception as exc:  # noqa: BLE001
                problems.append(f"float64 run raised {type(exc).__name__}: {exc}")
    status = "ok" if not problems else ("xfail" if c.xfail else "FAIL")
    text = "finite" if isinstance(result, Result) else "returned"
    if texts:
        text += " (warned: " + "; ".join(texts) + ")"
    if problems:
        text += " (" + "; ".join(problems) + ")"
    return Outcome(c, status, text, error, dtype_diff, seconds, texts, result.note if isinstance(result, Result) else "")


# ----------------------------------------------------------------------------------------------
# report
# ----------------------------------------------------------------------------------------------


def _cell(text: str, limit: int = 220) -> str:
    text = " ".join(str(text).split()).replace("|", "\\|")
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _num(x: Optional[float]) -> str:
    if x is None:
        return ""
    return "0" if x == 0 else f"{x:.2g}"


def table(outcomes: List[Outcome]) -> str:
    lines = [
        "| case | outcome | error vs reference | bound | f32 vs f64 | time (s) | status |",
        "|---|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        c = o.case
        err = "" if o.error is None else f"{_num(o.error)} ({c.reference})"
        expect = f"raises {c.raises.__name__}" if c.raises else _num(c.bound)
        outcome = o.outcome + (f"; {o.note}" if o.note else "")
        lines.append(f"| {c.name} | {_cell(outcome)} | {_cell(err, 120)} | {expect} | {_num(o.dtype_diff)} | "
                     f"{o.seconds:.3f} | {o.status} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(RESULTS / "stability_report.md"), help="markdown file to write")
    parser.add_argument("-k", default="", help="only cases whose name contains this")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (default 1: on a shared 2-core machine two threads make small FFTs "
                             "hundreds of times slower when the other core is busy)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    outcomes = [execute(c) for c in CASES if args.k in c.name]
    total = time.perf_counter() - start
    counts = {s: sum(o.status == s for o in outcomes) for s in ("ok", "FAIL", "xfail")}
    head = (f"# Stability report (DESIGN section 9): `python scripts/stability_report.py`\n\n{len(outcomes)} cases in {total:.1f} s on "
            f"{torch.get_num_threads()} threads, torch {torch.__version__}: " + ", ".join(f"{v} {k}" for k, v in counts.items())
            + ".\nError columns: the case's error against its reference (float32 run); f32 vs f64: max |float32 - "
            "float64| of the main output.\n\n")
    text = head + table(outcomes) + "\n"
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"written to {out}")
    return 1 if counts["FAIL"] else 0


if __name__ == "__main__":
    sys.exit(main())
