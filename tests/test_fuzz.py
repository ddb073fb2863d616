"""Fuzzing (DESIGN section 9): random and mutated input through the public functions.

Property of every target: the call either raises one of the library's errors
(:class:`torchdeblur.errors.TorchDeblurError`) or returns finite output of the documented shape;
never NaN/Inf, never an uncaught ``IndexError``/``ZeroDivisionError``/``KeyError``/
``RuntimeError`` (or any other exception) from inside. Library warnings are allowed and
counted; each example records what came out as a Hypothesis *event*, so

    python -m pytest tests/test_fuzz.py -p no:cacheprovider --hypothesis-show-statistics

prints per target the number of examples and the share of each outcome.

Two profiles (example counts per target are a weight times the profile's base count):

* ``default`` (the normal test run): derandomised and small, the whole file in well under a
  minute on 2 cores.
* ``long``: ``TORCHDEBLUR_FUZZ=long``, 28,000 examples over all targets (at least 10,000 asked),
  random seeds, about 4 to 6 minutes on 2 shared cores (15 allowed); run it as
  ``TORCHDEBLUR_FUZZ=long flock /tmp/torchdeblur-bench.lock python -m pytest tests/test_fuzz.py
  -p no:cacheprovider --hypothesis-show-statistics``.

The profiles are registered with Hypothesis as ``torchdeblur-default`` and ``torchdeblur-long``:
registering over Hypothesis' own ``default`` would change the active settings of every other
property test in the same pytest session.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from torchdeblur import projective_blur, spatially_variant_blur, spatially_variant_blur_adjoint
from torchdeblur.camera import Camera
from torchdeblur.deconv import METHODS, richardson_lucy, unsupervised_wiener, wiener
from torchdeblur.deconv.hyper_laplacian import hyper_laplacian
from torchdeblur.errors import TorchDeblurError, TorchDeblurWarning
from torchdeblur.field import PSFField
from torchdeblur.imu import ImuLog, read_imu
from torchdeblur.pipeline import deblur
from torchdeblur.psf import psf_field, rasterize

pytestmark = pytest.mark.usefixtures("one_thread")

# ----------------------------------------------------------------------------------------------
# profiles
# ----------------------------------------------------------------------------------------------

PROFILES = {
    # base = examples of a weight-1 target
    "default": dict(base=12, derandomize=True),
    "long": dict(base=1000, derandomize=False),
}
# target -> weight; the long profile runs sum(weights) * 1000 = 28,000 examples
WEIGHTS = {
    "imu_arrays": 4,
    "imu_streams": 2,
    "read_imu": 4,
    "read_imu_junk": 1,
    "psf_field": 2,
    "plan": 1,
    "rasterize": 3,
    "from_kernels": 2,
    "blur": 2,
    "blur_adjoint": 1,
    "projective_blur": 1,
    "deblur": 2,
    "deconvolve": 3,
}
PROFILE_NAME = os.environ.get("TORCHDEBLUR_FUZZ", "default").strip().lower() or "default"
if PROFILE_NAME not in PROFILES:
    raise ValueError(f"TORCHDEBLUR_FUZZ must be one of {sorted(PROFILES)}, got {PROFILE_NAME!r}")
for _name, _p in PROFILES.items():
    settings.register_profile(
        f"torchdeblur-{_name}",
        max_examples=_p["base"],
        derandomize=_p["derandomize"],
        deadline=None,
        database=None,
        print_blob=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )
PROFILE = settings.get_profile(f"torchdeblur-{PROFILE_NAME}")


def fuzz(target: str):
    """``@settings`` of ``target`` in the selected profile."""
    return settings(PROFILE, max_examples=max(1, WEIGHTS[target] * PROFILES[PROFILE_NAME]["base"]))


@pytest.fixture(autouse=True, scope="module")
def small_kernel_limit():
    """The property does not depend on the limit's value; a small one keeps each example's
    kernels in megabytes (the default, 2**28 elements, allows a gigabyte), so the refusal is
    exercised often and nothing swaps on a shared machine."""
    import torchdeblur.psf as psf

    before = psf.MAX_KERNEL_ELEMENTS
    psf.MAX_KERNEL_ELEMENTS = 2**22
    yield
    psf.MAX_KERNEL_ELEMENTS = before


# ----------------------------------------------------------------------------------------------
# the property
# ----------------------------------------------------------------------------------------------


def outcome(call, record: bool = True):
    """Run ``call``; return its value, or ``None`` after a library error.

    With ``record`` the outcome (``returned`` / ``raised <error>`` / ``warned <warning>``) is a
    Hypothesis event, counted by ``--hypothesis-show-statistics``. Library warnings are
    allowed; any other exception propagates and fails the example.
    """
    note = event if record else (lambda _: None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            value = call()
        except TorchDeblurError as exc:
            note(f"raised {type(exc).__name__}")
            assert str(exc), "a library error must carry a message"
            return None
    for kind in sorted({w.category.__name__ for w in caught}):
        note(f"warned {kind}")
    note("returned")
    return value


def assert_finite(x, what: str) -> None:
    if isinstance(x, torch.Tensor):
        bad = int((~torch.isfinite(x)).sum()) if x.is_floating_point() else 0
    else:
        arr = np.asarray(x)
        bad = int((~np.isfinite(arr)).sum()) if np.issubdtype(arr.dtype, np.inexact) else 0
    assert bad == 0, f"{what}: {bad} NaN/Inf value(s) returned"


EXTREME = st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 1e30, math.nan, math.inf, -math.inf, 5e-324])
MODERATE = st.floats(-20, 20, allow_nan=False)
ANY_FLOAT = st.one_of(MODERATE, MODERATE, MODERATE, EXTREME, st.floats())


# ----------------------------------------------------------------------------------------------
# ImuLog on random arrays
# ----------------------------------------------------------------------------------------------


def array_like(draw, n: int, width):
    """An array-like of about ``(n, width)`` (``width=None``: ``(n,)``): NumPy of any dtype, a
    list, a tensor, or something wrong."""
    shape = (n,) if width is None else (n, width)
    shape = draw(st.sampled_from([shape] * 6 + [(n + 1,) + shape[1:], (n, 2), (n, 3, 1), (), (n,)]))
    dtype = draw(st.sampled_from(["float64"] * 4 + ["float32", "int64", "uint8", "bool", "complex128", "float16", "object"]))
    if dtype in ("float64", "float32", "float16"):
        with np.errstate(over="ignore"):  # float32/float16 overflow to Inf: wanted
            arr = draw(hnp.arrays(np.float64, shape, elements=ANY_FLOAT)).astype(dtype)
    elif dtype in ("int64", "uint8"):
        arr = draw(hnp.arrays(np.int64, shape, elements=st.integers(0, 255))).astype(dtype)
    elif dtype == "bool":
        arr = draw(hnp.arrays(np.bool_, shape))
    elif dtype == "complex128":
        arr = draw(hnp.arrays(np.complex128, shape, elements=st.complex_numbers(max_magnitude=10)))
    else:
        arr = np.empty(shape, dtype=object)
        for idx in np.ndindex(shape):
            arr[idx] = draw(st.sampled_from([1.0, "x", None, [1.0], 2]))
    kind = draw(st.sampled_from(["numpy"] * 4 + ["list", "tensor"]))
    if kind == "list":
        return arr.tolist()
    if kind == "tensor" and arr.dtype.kind in "fiub" and arr.dtype != np.float16:
        return torch.from_numpy(np.ascontiguousarray(arr))
    return arr


def sorted_times(draw, n: int):
    kind = draw(st.sampled_from(["uniform", "jitter", "random", "clustered", "huge"]))
    if n == 0:
        return np.zeros(0)
    if kind == "uniform":
        return np.arange(n) * draw(st.sampled_from([1e-3, 0.01, 0.1, 1.0]))
    if kind == "jitter":
        dt = 0.01
        return np.arange(n) * dt + np.array(draw(st.lists(st.floats(-0.4 * dt, 0.4 * dt), min_size=n, max_size=n)))
    if kind == "clustered":
        base = np.arange(n) * 0.01
        base[: n // 2] = base[: n // 2] * 1e-9
        return base
    if kind == "huge":
        return 1e9 + np.arange(n) * draw(st.sampled_from([1e-7, 1e-3, 1.0]))
    return np.sort(np.array(draw(st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n))))


@st.composite
def imu_arrays(draw):
    n = draw(st.integers(0, 8))
    time = sorted_times(draw, n) if draw(st.booleans()) else array_like(draw, n, None)
    gyro = array_like(draw, n, 3)
    accel = None if draw(st.booleans()) else array_like(draw, n, 3)
    gravity = None if draw(st.booleans()) else array_like(draw, n, 3)
    return dict(time=time, gyro=gyro, accel=accel, gravity=gravity)


def check_log(log) -> None:
    assert isinstance(log, ImuLog)
    n = len(log)
    assert n >= 1 and log.time.shape == (n,) and log.gyro.shape == (n, 3)
    assert_finite(log.time, "time")
    assert_finite(log.gyro, "gyro")
    assert np.all(np.diff(log.time) > 0)
    for name in ("accel", "gravity"):
        arr = getattr(log, name)
        if arr is not None:
            assert arr.shape == (n, 3)
            assert_finite(arr, name)


@fuzz("imu_arrays")
@given(arrays=imu_arrays(), repair=st.booleans())
def test_imulog_on_random_arrays(arrays, repair):
    make = ImuLog.sanitized if repair else ImuLog
    log = outcome(lambda: make(**arrays))
    if log is None:
        return
    check_log(log)
    # and what a log offers afterwards
    if len(log) > 1:
        assert math.isfinite(log.rate) and log.rate > 0
        gaps = outcome(lambda: log.gaps())
        assert gaps is None or gaps.shape[1:] == (2,)
    a, b = float(log.time[0]), float(log.time[-1])
    outcome(lambda: log.require_span(a, b))
    sliced = outcome(lambda: log.slice(a, b))
    if sliced is not None:
        check_log(sliced)


@st.composite
def streams(draw):
    def stream(width_ok=True):
        m = draw(st.integers(0, 8))
        t = sorted_times(draw, m) + draw(st.sampled_from([0.0, 0.0013, -0.5, 3.0, 1e6]))
        v = draw(hnp.arrays(np.float64, (m, 3) if width_ok else (m, 2), elements=ANY_FLOAT))
        return (t, v) if draw(st.integers(0, 9)) else draw(st.sampled_from([(t,), t, None, (t, v, v)]))

    return dict(
        gyro=stream(),
        accel=None if draw(st.booleans()) else stream(draw(st.integers(0, 9)) > 0),
        gravity=None if draw(st.booleans()) else stream(),
        gap_factor=draw(st.sampled_from([2.5, 2.5, 1.0, 1.5, math.nan, 100.0])),
    )


@fuzz("imu_streams")
@given(kwargs=streams())
def test_from_streams_on_random_streams(kwargs):
    log = outcome(lambda: ImuLog.from_streams(**kwargs))
    if log is not None:
        check_log(log)


# ----------------------------------------------------------------------------------------------
# read_imu on mutated files
# ----------------------------------------------------------------------------------------------

GCSV_HEAD = "GYROFLOW IMU LOG\nversion,1.3\nid,fuzz\norientation,YxZ\ntscale,0.001\ngscale,0.01\nascale,0.00048828125\n"


def base_files(kind: str, rows) -> dict:
    """``{relative path: text}`` of a small valid log of ``kind``."""
    if kind == "csv":
        head = "time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z,gravity_x,gravity_y,gravity_z\n"
        body = "".join(
            f"{0.01 * i!r},{r[0]!r},{r[1]!r},{r[2]!r},{r[3]!r},{9.8 + r[4]!r},{r[5]!r},0.0,1.0,0.0\n"
            for i, r in enumerate(rows))
        return {"log.csv": head + body}
    if kind == "android":
        return {
            "gyroscope.txt": "".join(f"{10_000_000 * (i + 1)} {r[0]!r} {r[1]:.7E} {r[2]!r}\n" for i, r in enumerate(rows)),
            "accelerometer.txt": "".join(
                f"{10_000_000 * i + 3_000_000} {r[3]!r} {9.8 + r[4]!r} {r[5]!r}\n" for i, r in enumerate(rows + rows[:1])),
        }
    if kind == "gcsv":
        return {"log.gcsv": GCSV_HEAD + "t,gx,gy,gz,ax,ay,az\n" + "".join(
            f"{10 * i},{int(r[0] * 100)},{int(r[1] * 100)},{int(r[2] * 100)},0,0,{2048 + int(r[5])}\n" for i, r in enumerate(rows))}
    # sensorlogger
    ns0 = 1662982563186761700

    def table(values):
        return "time,seconds_elapsed,z,y,x\n" + "".join(
            f"{ns0 + 10_000_000 * i},{0.01 * i!r},{v[2]!r},{v[1]!r},{v[0]!r}\n" for i, v in enumerate(values))

    return {
        "Gyroscope.csv": table([r[:3] for r in rows]),
        "Accelerometer.csv": table([r[3:] for r in rows]),
        "Gravity.csv": table([[0.0, -9.8, 0.0] for _ in rows]),
        "Metadata.csv": "version,device name,platform\n3,fuzz,ios\n",
    }


SEPARATOR = {"csv": ",", "android": " ", "gcsv": ",", "sensorlogger": ","}
HUGE = ["1e400", "-1e400", "1e308", "-1e308", "9" * 400, "nan", "inf", "-inf", "-0", "1e-320", "0x10", "1_000",
        "9223372036854775808", "-9223372036854775809", "1e19", "4611686018427387904"]


def mutate(draw, text: str, sep: str) -> str:
    lines = text.split("\n")
    for _ in range(draw(st.integers(0, 3))):
        if not lines:
            lines = [""]
        i = draw(st.integers(0, len(lines) - 1))
        how = draw(st.sampled_from(
            ["truncate", "text", "huge", "drop_row", "drop_field", "drop_column", "duplicate", "swap", "blank", "empty",
             "junk"]))
        fields = lines[i].split(sep)
        j = draw(st.integers(0, max(len(fields) - 1, 0)))
        if how == "truncate":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        elif how == "text":
            fields[j] = draw(st.text(max_size=8))
            lines[i] = sep.join(fields)
        elif how == "huge":
            fields[j] = draw(st.sampled_from(HUGE))
            lines[i] = sep.join(fields)
        elif how == "drop_row":
            del lines[i]
        elif how == "drop_field":
            del fields[j]
            lines[i] = sep.join(fields)
        elif how == "drop_column":  # the same field from every line: a missing column
            lines = [sep.join(f for k, f in enumerate(line.split(sep)) if k != j) for line in lines]
        elif how == "duplicate":
            lines.insert(i, lines[i])
        elif how == "swap":
            k = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[k] = lines[k], lines[i]
        elif how == "blank":
            lines.insert(i, draw(st.sampled_from(["", "   ", "#", "\t"])))
        elif how == "empty":
            lines = []
        else:
            lines[i] = draw(st.binary(max_size=12)).decode("latin-1")
    return "\n".join(lines)


@st.composite
def mutated_logs(draw):
    kind = draw(st.sampled_from(["csv", "android", "gcsv", "sensorlogger"]))
    rows = draw(st.lists(st.lists(st.floats(-3, 3), min_size=6, max_size=6), min_size=1, max_size=6))
    files = base_files(kind, rows)
    names = list(files)
    for name in draw(st.lists(st.sampled_from(names), min_size=1, max_size=2, unique=True)):
        files[name] = mutate(draw, files[name], SEPARATOR[kind])
    if len(names) > 1 and draw(st.integers(0, 5)) == 0:
        del files[draw(st.sampled_from(names[1:]))]  # a stream's file missing
    encoding = draw(st.sampled_from(["utf-8", "utf-8", "utf-8-sig", "latin-1", "utf-16"]))
    fmt = draw(st.sampled_from([None, None, kind, "csv", "android", "gcsv"]))
    return kind, files, encoding, fmt, draw(st.booleans())


def write_files(folder: Path, files: dict, encoding: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.iterdir():
        old.unlink()
    for name, text in files.items():
        (folder / name).write_bytes(text.encode(encoding, "surrogatepass") if encoding != "latin-1"
                                    else text.encode("latin-1", "replace"))


def read_or_raise(path: Path, fmt, repair):
    try:
        return read_imu(path, format=fmt, repair=repair)
    except ImportError:  # a .mat without mat-io: documented, says how to install
        event("raised ImportError (mat-io)")
        raise TorchDeblurError("mat-io missing") from None


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@fuzz("read_imu")
@given(case=mutated_logs())
def test_read_imu_on_mutated_files(scratch, case):
    kind, files, encoding, fmt, repair = case
    folder = scratch / "log"
    write_files(folder, files, encoding)
    target = folder if kind in ("android", "sensorlogger") and (fmt is None or fmt == kind) else folder / next(iter(files))
    if not target.exists():
        return
    log = outcome(lambda: read_or_raise(target, fmt, repair))
    if log is not None:
        check_log(log)
        assert log.time[0] == log.meta["time_origin"]  # the file's clock, never re-based


@fuzz("read_imu_junk")
@given(data=st.binary(max_size=300) | st.sampled_from([b"", b"\x00" * 40, b"\xff\xfe", b"MATLAB 5.0 MAT-file" + b"\x00" * 200,
                                                       b"\x89HDF\r\n\x1a\n" + b"\x00" * 64, b"GYROFLOW IMU LOG\n",
                                                       b"time,gyro_x,gyro_y,gyro_z\n", b"\n\n\n", b"1 2 3 4\n" * 3]),
       suffix=st.sampled_from([".csv", ".txt", ".gcsv", ".mat", ""]),
       fmt=st.sampled_from([None, "csv", "android", "gcsv", "matlab"]))
def test_read_imu_on_junk_bytes(scratch, data, suffix, fmt):
    path = scratch / f"junk{suffix}"
    path.write_bytes(data)
    log = outcome(lambda: read_or_raise(path, fmt, False))
    if log is not None:
        check_log(log)


# ----------------------------------------------------------------------------------------------
# psf_field on random small logs
# ----------------------------------------------------------------------------------------------


@st.composite
def psf_cases(draw):
    n = draw(st.integers(1, 12))
    t = sorted_times(draw, n)
    if np.unique(t).size < n:
        t = np.arange(n) * 0.01
    rate = draw(st.sampled_from([0.0, 0.05, 0.5, 3.0, 10.0, 12.0, 40.0, 1e3]))
    gyro = rate * np.array(draw(st.lists(st.lists(st.floats(-1, 1), min_size=3, max_size=3), min_size=n, max_size=n)))
    accel = None
    gravity = None
    if draw(st.booleans()):
        accel = np.array(draw(st.lists(st.lists(st.floats(-30, 30), min_size=3, max_size=3), min_size=n, max_size=n)))
        if draw(st.booleans()):
            gravity = np.tile([0.0, 1.0, 0.0], (n, 1))
    a, b = float(t[0]), float(t[-1])
    span = b - a
    start = draw(st.sampled_from([a, a + 0.3 * span, a - 0.1, b, a + 0.5 * span]))
    length = draw(st.sampled_from([0.0, 1e-6, 1e-3, 0.01, 0.5 * span, span, 2 * span + 1e-3]))
    focal_px = draw(st.sampled_from([20.0, 100.0, 3000.0]))
    h, w = draw(st.integers(1, 40)), draw(st.integers(1, 40))
    cam = dict(focal_length_mm=focal_px * 0.0017, pixel_size_mm=0.0017, image_size=(h, w),
               readout_time=draw(st.sampled_from([0.0, 0.0, 1e-3, 0.03])),
               time_offset=draw(st.sampled_from([0.0, 0.0, 1e-3, -0.2])))
    kwargs = dict(
        grid=(draw(st.integers(1, 4)), draw(st.integers(1, 5))),
        distance=draw(st.sampled_from([None, None, 0.05, 1.0, 1e3, math.inf])),
        kernel_size=draw(st.sampled_from([None, None, None, 1, 3, 4, 15])),
        max_step=draw(st.sampled_from([0.25, 0.25, 1.0, 0.05])),
        integrator=draw(st.sampled_from(["so3", "so3", "seed"])),
        initial_velocity=draw(st.sampled_from(["zero", "zero-mean"])),
        dtype=draw(st.sampled_from([torch.float32, torch.float64, torch.float16])),
    )
    return dict(time=t, gyro=gyro, accel=accel, gravity=gravity), cam, (start, start + length), kwargs


def log_and_camera(arrays, cam_kwargs):
    """The case's ImuLog and Camera, or ``(None, None)`` (an event) where either refuses its input."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        log = outcome(lambda: ImuLog(**arrays), record=False)
        cam = outcome(lambda: Camera(**cam_kwargs), record=False)
    if log is None or cam is None:
        event("input refused by ImuLog or Camera")
        return None, None
    return log, cam


@fuzz("psf_field")
@given(case=psf_cases())
def test_psf_field_on_random_small_logs(case):
    arrays, cam_kwargs, exposure, kwargs = case
    log, cam = log_and_camera(arrays, cam_kwargs)
    if log is None:
        return
    field = outcome(lambda: psf_field(log, cam, exposure, **kwargs))
    if field is None:
        return
    k = field.kernels
    gh, gw = kwargs["grid"]
    assert k.shape[:2] == (gh, gw) and k.shape[-1] % 2 == 1 and k.dtype == kwargs["dtype"]
    assert_finite(k, "kernels")
    assert float(k.min()) >= 0
    tol = 1e-2 if k.dtype == torch.float16 else 1e-5
    torch.testing.assert_close(k.double().sum((-2, -1)), torch.ones(gh, gw, dtype=torch.float64), rtol=0, atol=tol)
    assert_finite(field.paths, "paths")


@fuzz("plan")
@given(case=psf_cases())
def test_make_plan_and_homographies_on_random_small_logs(case):
    from torchdeblur.plan import make_plan
    from torchdeblur.psf import homographies

    arrays, cam_kwargs, exposure, kwargs = case
    log, cam = log_and_camera(arrays, cam_kwargs)
    if log is None:
        return
    plan = outcome(lambda: make_plan(log, cam, exposure, kwargs["distance"], samples=16))
    if plan is not None:
        assert math.isfinite(plan.blur_px) and plan.blur_px >= 0
        assert len(plan.grid) == 2 and min(plan.grid) >= 1
        assert all(math.isfinite(d.error_px) for d in plan.decisions), [(d.name, d.error_px) for d in plan.decisions]
    times = np.linspace(exposure[0], exposure[1], 5)
    hs = outcome(lambda: homographies(log, cam, times, kwargs["distance"], integrator=kwargs["integrator"]), record=False)
    if hs is not None:
        assert hs.shape == (5, 3, 3)
        assert_finite(hs, "homographies")


# ----------------------------------------------------------------------------------------------
# rasterize on random paths
# ----------------------------------------------------------------------------------------------


@st.composite
def raster_cases(draw):
    p, s = draw(st.integers(0, 4)), draw(st.integers(0, 24))
    shape = draw(st.sampled_from([(p, s, 2)] * 6 + [(p, s), (p, s, 3), (s, 2)]))
    scale = draw(st.sampled_from([0.0, 0.4, 3.0, 12.0]))
    values = draw(hnp.arrays(np.float64, shape, elements=st.floats(-1, 1) | EXTREME))
    dtype = draw(st.sampled_from([torch.float64, torch.float32, torch.float16, torch.bfloat16, torch.int64, torch.complex64]))
    d = torch.from_numpy(values * scale) if scale else torch.from_numpy(values)
    if draw(st.booleans()):
        d = torch.round(d * 2) / 2  # exact pixel centres and half-pixel edges
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = d.to(dtype)
    if draw(st.booleans()) and d.ndim == 3:
        d = d.transpose(0, 1).contiguous().transpose(0, 1)  # non-contiguous
    weights = None
    wk = draw(st.sampled_from(["none", "none", "S", "PS", "bad"]))
    if wk != "none":
        wshape = {"S": (s,), "PS": (p, s), "bad": (s + 1,)}[wk]
        weights = torch.from_numpy(draw(hnp.arrays(np.float64, wshape, elements=st.floats(0, 3) | EXTREME)))
    kernel_size = draw(st.sampled_from([None, None, 1, 2, 3, 5, 8, 25, -1]))
    out = draw(st.sampled_from([None, torch.float32, torch.float64]))
    return d, weights, kernel_size, out



@fuzz("rasterize")
@given(case=raster_cases())
def test_rasterize_on_random_paths(case):
    d, weights, kernel_size, dtype = case
    k = outcome(lambda: rasterize(d, weights, kernel_size, dtype=dtype))
    if k is None:
        return
    assert k.ndim == 3 and k.shape[0] == d.shape[0] and k.shape[1] == k.shape[2] and k.shape[1] % 2 == 1
    assert_finite(k, "kernels")
    assert float(k.min()) >= 0 if k.numel() else True
    if k.numel():
        tol = 1e-2 if k.dtype in (torch.float16, torch.bfloat16) else 1e-5
        torch.testing.assert_close(k.double().sum((-2, -1)), torch.ones(k.shape[0], dtype=torch.float64), rtol=0, atol=tol)


# ----------------------------------------------------------------------------------------------
# images, PSFs and the blur
# ----------------------------------------------------------------------------------------------

IMAGE_DTYPES = [torch.float32, torch.float64, torch.float16, torch.bfloat16]


@st.composite
def images(draw, max_side=12):
    b, c = draw(st.integers(1, 2)), draw(st.integers(1, 3))
    h, w = draw(st.integers(1, max_side)), draw(st.integers(1, max_side))
    kind = draw(st.sampled_from(["random", "random", "black", "white", "clipped", "extreme"]))
    gen = torch.Generator().manual_seed(draw(st.integers(0, 2**31 - 1)))
    x = torch.rand(b, c, h, w, generator=gen, dtype=torch.float64)
    if kind == "black":
        x = torch.zeros_like(x)
    elif kind == "white":
        x = torch.ones_like(x)
    elif kind == "clipped":
        x = (2 * x).clamp(max=1.0)
    elif kind == "extreme":
        x = x * draw(st.sampled_from([1e-30, 1e4, -1.0]))
    if draw(st.integers(0, 9)) == 0:
        x[0, 0, 0, 0] = draw(st.sampled_from([math.nan, math.inf]))
    dtype = draw(st.sampled_from(IMAGE_DTYPES + [torch.float32] * 2 + [torch.uint8]))
    x = x.to(dtype) if dtype != torch.uint8 else (x.clamp(0, 1) * 255).to(torch.uint8)
    layout = draw(st.sampled_from(["contiguous", "contiguous", "channels_last", "transposed", "strided", "3d", "2d"]))
    if layout == "channels_last":
        x = x.contiguous(memory_format=torch.channels_last)
    elif layout == "transposed":
        x = x.transpose(-1, -2).contiguous().transpose(-1, -2)
    elif layout == "strided":
        x = torch.repeat_interleave(x, 2, dim=-1)[..., ::2]
    elif layout == "3d":
        x = x[0]
    elif layout == "2d":
        x = x[0, 0]
    return x


@st.composite
def fields_for(draw, image):
    h, w = image.shape[-2:]
    batch = image.shape[0] if image.ndim == 4 else 1
    gh, gw = draw(st.integers(1, 4)), draw(st.integers(1, 4))
    k = draw(st.sampled_from([1, 1, 2, 3, 3, 4, 5, 7, 9, 15, 27]))
    lead = (batch,) if draw(st.integers(0, 3)) == 0 and image.ndim == 4 else ()
    lead = draw(st.sampled_from([lead, lead, lead, (batch + 1,)])) if lead else lead
    kind = draw(st.sampled_from(["random", "random", "delta", "box", "line", "unnormalised", "negative", "nan", "zero",
                                 "huge"]))
    gen = torch.Generator().manual_seed(draw(st.integers(0, 2**31 - 1)))
    kern = torch.rand(*lead, gh, gw, k, k, generator=gen, dtype=torch.float64)
    if kind == "delta":
        kern = torch.zeros_like(kern)
        kern[..., k // 2, k // 2] = 1.0
    elif kind == "box":
        kern = torch.ones_like(kern)
    elif kind == "line":
        kern = torch.zeros_like(kern)
        kern[..., k // 2, :] = 1.0
    elif kind == "negative":
        kern = kern - 0.5
    elif kind == "nan":
        kern[..., 0, 0] = math.nan
    elif kind == "zero":
        kern = torch.zeros_like(kern)
    elif kind == "huge":  # beyond float16 / float32 range
        kern = kern * draw(st.sampled_from([1e5, 1e39, 1e300]))
    normalise = kind not in ("unnormalised", "huge") and draw(st.integers(0, 4)) > 0
    kdtype = draw(st.sampled_from([torch.float64, torch.float32, torch.float32, torch.float16]))
    size = (h, w) if draw(st.integers(0, 9)) else (h + 1, w)
    return kern.to(kdtype), size, normalise


def make_field(kern, size, normalise):
    return PSFField.from_kernels(kern, size, normalize=normalise)


@st.composite
def blur_cases(draw):
    image = draw(images())
    kern, size, normalise = draw(fields_for(image))
    options = dict(
        border_type=draw(st.sampled_from(["reflect", "replicate", "circular", "constant", "wrap"])),
        window=draw(st.sampled_from(["hat", "hat", "cosine"])),
        overlap=draw(st.sampled_from([1.0, 1.0, 0.0, 0.5, 1.5])),
        method=draw(st.sampled_from(["auto", "auto", "fft", "direct"])),
    )
    return image, kern, size, normalise, options


def field_or_none(kern, size, normalise):
    """The case's PSFField, or ``None`` (an event) where ``PSFField.from_kernels`` refuses it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        field = outcome(lambda: make_field(kern, size, normalise), record=False)
    if field is None:
        event("input refused by PSFField.from_kernels")
    return field


def check_image_out(y, x) -> None:
    assert isinstance(y, torch.Tensor)
    assert y.shape == x.shape, f"output shape {tuple(y.shape)} != input shape {tuple(x.shape)}"
    assert y.dtype == x.dtype
    assert_finite(y, "output")


@fuzz("from_kernels")
@given(case=blur_cases())
def test_from_kernels_on_random_kernels(case):
    _, kern, size, normalise, _ = case
    field = outcome(lambda: make_field(kern, size, normalise))
    if field is not None:
        assert field.kernel_size % 2 == 1
        assert_finite(field.kernels, "kernels")
        assert float(field.kernels.min()) >= 0


@fuzz("blur")
@given(case=blur_cases())
def test_spatially_variant_blur_on_random_images_and_psfs(case):
    image, kern, size, normalise, options = case
    field = field_or_none(kern, size, normalise)
    if field is None:
        return
    y = outcome(lambda: spatially_variant_blur(image, field, **options))
    if y is None:
        return
    check_image_out(y, image)
    # b(p) = sum_q a(p, q) x(q) with a >= 0 and sum_q a(p, q) = c(p), the blur of an all-ones
    # image (the windows weight the input, so c is 1 only where neighbouring PSFs share their
    # centroid): min(x) c <= b <= max(x) c pointwise; a zero border joins 0 to the range
    x = image.double()
    ones = spatially_variant_blur(torch.ones_like(x), field.to(torch.float64),
                                  **{**options, "border_type": "replicate"})
    lo, hi = float(x.min()), float(x.max())
    if options["border_type"] == "constant":
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    eps = {torch.float16: 2e-3, torch.bfloat16: 2e-2, torch.float32: 1e-5}.get(image.dtype, 1e-10)
    slack = eps * max(1.0, abs(lo), abs(hi)) * float(ones.abs().max())
    yd = y.double().reshape(ones.shape)
    assert bool((yd >= lo * ones - slack).all()) and bool((yd <= hi * ones + slack).all())


@fuzz("blur_adjoint")
@given(case=blur_cases())
def test_blur_adjoint_on_random_images_and_psfs(case):
    image, kern, size, normalise, options = case
    field = field_or_none(kern, size, normalise)
    if field is None:
        return
    y = outcome(lambda: spatially_variant_blur_adjoint(image, field, **options))
    if y is not None:
        check_image_out(y, image)


@st.composite
def projective_cases(draw):
    image = draw(images(max_side=10))
    s = draw(st.integers(0, 5))
    base = np.tile(np.eye(3), (s, 1, 1))
    noise = draw(hnp.arrays(np.float64, (s, 3, 3), elements=st.floats(-1, 1)))
    scale = draw(st.sampled_from([0.0, 1e-3, 0.1, 1.0, 10.0]))
    hom = base + scale * noise
    if s and draw(st.integers(0, 5)) == 0:
        hom[0] = draw(st.sampled_from([np.zeros((3, 3)), -np.eye(3), np.full((3, 3), math.nan), np.diag([1.0, 1.0, 1e-300])]))
    special = st.sampled_from([0.0, 1e-300, 5e-324, -1.0, math.nan, math.inf, 1e3, 1e39, 1e300])
    weights = None if draw(st.booleans()) else draw(hnp.arrays(np.float64, (s,), elements=st.floats(0, 1) | special))
    border = draw(st.sampled_from(["reflect", "replicate", "circular", "constant"]))
    return image, hom, weights, border


@fuzz("projective_blur")
@given(case=projective_cases())
def test_projective_blur_on_random_homographies(case):
    image, hom, weights, border = case
    y = outcome(lambda: projective_blur(image, hom, weights, border_type=border))
    if y is not None:
        check_image_out(y, image)


# ----------------------------------------------------------------------------------------------
# deconvolution
# ----------------------------------------------------------------------------------------------


# fast settings: the property is about finiteness, not quality
FIELD_OPTIONS = {"richardson_lucy": {"num_iter": 3}, "wiener": {}, "hyper_laplacian": {"beta_max": 8.0},
                 "unsupervised_wiener": {"burnin": 2, "min_num_iter": 2, "num_iter": 6, "generator": 0},
                 "unsupervised_wiener_skimage": {"num_iter": 6, "user_params": {"burnin": 2, "min_num_iter": 2}},
                 "total_variation": {"num_iter": 2, "inner_iterations": 3}}
SINGLE_PSF = {  # name -> (function, fast options)
    "wiener": (wiener, {"num_iter": 3}),
    "richardson_lucy": (richardson_lucy, {"num_iter": 3}),
    "unsupervised_wiener": (unsupervised_wiener, {"burnin": 2, "min_num_iter": 2, "num_iter": 6, "generator": 0}),
    "hyper_laplacian": (hyper_laplacian, {"beta_max": 8.0}),
}


@fuzz("deblur")
@given(case=blur_cases(), which=st.integers(0, 7))
def test_deblur_on_random_images_and_psfs(case, which):
    methods = sorted(METHODS)
    image, kern, size, normalise, _ = case
    method = methods[which % len(methods)]
    field = field_or_none(kern, size, normalise)
    if field is None:
        return
    event(f"method {method}")
    y = outcome(lambda: deblur(image, field, method=method, options=FIELD_OPTIONS.get(method)))
    if y is not None:
        check_image_out(y, image)


@st.composite
def single_psf_cases(draw):
    image = draw(images(max_side=10))
    k = draw(st.sampled_from([1, 2, 3, 4, 5, 9, 15]))
    lead = draw(st.sampled_from([(), (), (image.shape[0] if image.ndim == 4 else 1,), (3,)]))
    gen = torch.Generator().manual_seed(draw(st.integers(0, 2**31 - 1)))
    psf = torch.rand(*lead, k, k, generator=gen, dtype=torch.float64)
    kind = draw(st.sampled_from(["random", "random", "delta", "box", "negative", "nan", "zero", "unnormalised", "rect"]))
    if kind == "delta":
        psf = torch.zeros_like(psf)
        psf[..., k // 2, k // 2] = 1.0
    elif kind == "box":
        psf = torch.ones_like(psf)
    elif kind == "negative":
        psf = psf - 0.5
    elif kind == "nan":
        psf[..., 0, 0] = math.nan
    elif kind == "zero":
        psf = torch.zeros_like(psf)
    elif kind == "rect":
        psf = psf[..., : max(1, k - 1), :]
    if kind not in ("unnormalised", "zero", "nan"):
        sums = psf.sum((-2, -1), keepdim=True)
        psf = torch.where(sums != 0, psf / sums, psf)
    psf = psf.to(draw(st.sampled_from([torch.float64, torch.float32, torch.float16])))
    return image, psf, draw(st.sampled_from(sorted(SINGLE_PSF)))


@fuzz("deconvolve")
@given(case=single_psf_cases())
def test_single_psf_deconvolvers_on_random_images_and_psfs(case):
    image, psf, method = case
    fn, options = SINGLE_PSF[method]
    event(f"method {method}")
    y = outcome(lambda: fn(image, psf, **options))
    if y is not None:
        check_image_out(y, image)


# ----------------------------------------------------------------------------------------------
# found by fuzzing in blur.py (fixed there since): finite input in, Inf/NaN out
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("fn", [spatially_variant_blur, spatially_variant_blur_adjoint], ids=lambda f: f.__name__)
def test_blur_kernels_beyond_float32_range_are_refused(fn):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        field = PSFField.from_kernels(torch.full((5, 5), 1e39, dtype=torch.float64), (9, 11))
    with pytest.raises(TorchDeblurError, match="float32"):
        fn(torch.rand(1, 1, 9, 11), field)


def test_projective_blur_weights_beyond_float32_range_are_refused():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        with pytest.raises(TorchDeblurError, match="`weights`"):
            projective_blur(torch.rand(1, 1, 9, 11), np.eye(3)[None], np.array([1e300]))


# ----------------------------------------------------------------------------------------------
# found by fuzzing: finite float64 kernels beyond float32's range, cast to a float32 image's dtype
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["wiener", "richardson_lucy", "total_variation", "unsupervised_wiener", "hyper_laplacian"])
def test_deblur_kernels_beyond_float32_range(method):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        field = PSFField.from_kernels(torch.full((3, 4, 5, 5), 1e39, dtype=torch.float64), (37, 53))
        try:
            y = deblur(torch.rand(1, 1, 37, 53), field, method=method, options=FIELD_OPTIONS.get(method))
        except TorchDeblurError:
            return
    assert_finite(y, method)
