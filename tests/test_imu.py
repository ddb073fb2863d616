"""Tests of torchdeblur.imu: ImuLog checks, alignment, gaps, and every reader on real files."""

from __future__ import annotations

import dataclasses
import pickle
import sys
import warnings

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from torchdeblur.errors import (
    ExposureError,
    ImuFormatError,
    InputTypeError,
    InputValueError,
    ShapeError,
    TorchDeblurError,
    TorchDeblurWarning,
)
from torchdeblur.imu import (
    DEFAULT_GAP_FACTOR,
    IMU_FORMATS,
    STANDARD_GRAVITY,
    ImuLog,
    gcsv_orientation_matrix,
    read_imu,
)

G0 = STANDARD_GRAVITY
SENSORLOGGER = "iphone_sensorlogger/2022-09-12_11-36-02"


def make_log(n=50, rate=100.0, t0=0.0, accel=True, gravity=True, gaps=()):
    """A well-formed log: smooth rates, accel ~ gravity at rest, optional holes (index, seconds)."""
    t = t0 + np.arange(n) / rate
    for i, hole in gaps:
        t[i:] += hole
    w = np.stack([0.1 * np.sin(t), 0.2 * np.cos(t), 0.05 * t], axis=1)
    g = np.tile([0.0, 0.0, -1.0], (n, 1))
    a = g * G0 + 0.01 * w
    return ImuLog(t, w, accel=a if accel else None, gravity=g if gravity else None)


def no_warnings():
    ctx = warnings.catch_warnings()
    ctx.__enter__()
    warnings.simplefilter("error")
    return ctx


# --------------------------------------------------------------------------------------------
# ImuLog construction
# --------------------------------------------------------------------------------------------


def test_construct_copies_to_read_only_float64():
    t = np.arange(5, dtype=np.float32) / 100
    w = np.zeros((5, 3), dtype=np.int64)
    log = ImuLog(t, w, meta={"a": 1})
    assert log.time.dtype == np.float64 and log.gyro.dtype == np.float64
    assert not log.time.flags.writeable and not log.gyro.flags.writeable
    w[0, 0] = 7  # the caller's array is not shared
    assert log.gyro[0, 0] == 0
    with pytest.raises(ValueError):
        log.time[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        log.time = t
    assert log.meta == {"a": 1} and log.accel is None and log.gravity is None


@pytest.mark.parametrize("kind", ["list", "torch32", "torch64", "numpy"])
def test_construct_from_array_likes(kind):
    t, w = [0.0, 0.01, 0.02], [[0.1, 0.2, 0.3]] * 3
    conv = {"list": lambda x: x, "numpy": np.asarray, "torch32": lambda x: torch.tensor(x, dtype=torch.float32),
            "torch64": lambda x: torch.tensor(x, dtype=torch.float64)}[kind]
    log = ImuLog(conv(t), conv(w))
    np.testing.assert_allclose(log.gyro, np.asarray(w), rtol=1e-6)
    assert len(log) == 3 and log.rate == pytest.approx(100.0, rel=1e-5)


def test_single_sample_is_allowed():
    log = ImuLog([2.0], [[0.0, 0.0, 0.1]])
    assert len(log) == 1 and log.duration == 0.0 and log.gaps().shape == (0, 2)
    log.require_span(2.0, 2.0)
    with pytest.raises(InputValueError, match="`rate` needs at least 2 samples"):
        _ = log.rate
    with pytest.raises(ExposureError, match="not covered"):
        log.require_span(2.0, 2.01)
    assert "1 samples" in repr(log)


def test_properties_and_repr():
    log = make_log(n=101, rate=200.0, t0=3.0)
    assert log.rate == pytest.approx(200.0)
    assert log.duration == pytest.approx(0.5)
    assert repr(log).startswith("ImuLog(101 samples, [3, 3.5] s, 200 Hz, gyro, accel, gravity")


def test_pickle_round_trip():
    log = make_log()
    back = pickle.loads(pickle.dumps(log))
    np.testing.assert_array_equal(back.gyro, log.gyro)
    np.testing.assert_array_equal(back.accel, log.accel)


N5 = np.arange(5) / 100.0
Z5 = np.zeros((5, 3))


def _with(index, value, base=None):
    arr = (Z5 if base is None else base).copy()
    arr[index] = value
    return arr


BAD_INPUT = [
    (dict(time=np.zeros((5, 1)), gyro=Z5), ShapeError, r"`time` must have shape \(N,\), got \(5, 1\)"),
    (dict(time=[], gyro=np.zeros((0, 3))), ShapeError, r"`time` must hold at least 1 sample"),
    (dict(time=N5, gyro=np.zeros((5, 4))), ShapeError, r"`gyro` must have shape \(N, 3\) with N = 5 .*got \(5, 4\)"),
    (dict(time=N5, gyro=np.zeros((4, 3))), ShapeError, r"`gyro` must have shape \(N, 3\) with N = 5"),
    (dict(time=N5, gyro=np.zeros(15)), ShapeError, r"`gyro` must have shape \(N, 3\).*got \(15,\)"),
    (dict(time=N5, gyro=Z5, accel=np.zeros((5, 2))), ShapeError, r"`accel` must have shape \(N, 3\)"),
    (dict(time=N5, gyro=Z5, gravity=np.zeros((6, 3))), ShapeError, r"`gravity` must have shape \(N, 3\).*\(6, 3\)"),
    (dict(time=_with(2, np.nan, N5), gyro=Z5), InputValueError, r"`time` must be finite, got nan at index 2"),
    (dict(time=N5, gyro=_with((3, 1), np.nan)), InputValueError, r"`gyro` must be finite, got \[0, nan, 0\] at index 3"),
    (dict(time=N5, gyro=Z5, accel=_with((2, 0), np.inf, Z5 + 9.8)), InputValueError, r"`accel` must be finite.*index 2"),
    (dict(time=N5, gyro=Z5, gravity=_with((4, 2), -np.inf, Z5 + 0.5)), InputValueError, r"`gravity` must be finite.*index 4"),
    (dict(time=[0.0, 0.01, 0.005, 0.03, 0.04], gyro=Z5), InputValueError,
     r"`time` must be strictly increasing, but time\[2\] = 0.005 < time\[1\] = 0.01 \(unsorted; first bad index 2"),
    (dict(time=[0.0, 0.01, 0.02, 0.02, 0.04], gyro=Z5), InputValueError,
     r"`time` must be strictly increasing.*\(duplicated timestamp; first bad index 3"),
    (dict(time=[0.0, 5e-324, 0.02, 0.03, 0.04], gyro=Z5), InputValueError,
     r"`time`\[0\] and \[1\] are 5e-324 s apart: too close for their rate to exist in float64"),
    (dict(time=N5, gyro=Z5.astype(str)), InputTypeError, r"`gyro` must be a real numeric array, got strings"),
    (dict(time=N5, gyro=Z5 + 1j), InputTypeError, r"`gyro` must be a real numeric array, got complex"),
    (dict(time=N5, gyro=torch.zeros(5, 3, dtype=torch.complex64)), InputTypeError, r"`gyro` must be a real numeric"),
    (dict(time=N5 > 0, gyro=Z5), InputTypeError, r"`time` must be a real numeric array, got booleans"),
    (dict(time=N5, gyro=None), InputTypeError, r"`gyro` must be a numeric array"),
    (dict(time=N5, gyro=[[0, 0, 0], [0, 0]]), InputTypeError, r"`gyro` must be a numeric array"),
    (dict(time=np.array(["2020-01-01"] * 5, dtype="datetime64[ns]"), gyro=Z5), InputTypeError, r"`time`.*datetimes"),
    (dict(time=N5, gyro=Z5, meta=[1, 2]), InputTypeError, r"`meta` must be a mapping"),
]


@pytest.mark.parametrize("kwargs, error, match", BAD_INPUT, ids=[m[:40] for _, _, m in BAD_INPUT])
def test_bad_input_raises_naming_the_argument(kwargs, error, match):
    with pytest.raises(error, match=match):
        ImuLog(**kwargs)


def test_errors_are_library_and_builtin_types():
    with pytest.raises(ValueError):
        ImuLog([0.0, 0.0], np.zeros((2, 3)))
    with pytest.raises(TypeError):
        ImuLog([0.0, 1.0], np.zeros((2, 3)), meta="x")


UNIT_CASES = [
    (dict(gyro=np.full((5, 3), 60.0)), r"`gyro` reaches \|60\| rad/s.*looks like deg/s"),
    (dict(gravity=np.tile([0.0, 0.0, -9.81], (5, 1))), r"`gravity` has median norm 9.81: it looks like m/s²"),
    (dict(gravity=np.tile([0.0, 0.0, 0.1], (5, 1))), r"`gravity` has median norm 0.1, expected about 1"),
    (dict(accel=np.tile([0.0, 0.0, 1.0], (5, 1))), r"`accel` has median norm 1: it looks like g"),
    (dict(accel=np.tile([0.0, 0.01, 0.0], (5, 1))), r"`accel` has median norm 0.01 m/s²: .*gravity removed"),
]


@pytest.mark.parametrize("kwargs, match", UNIT_CASES, ids=["deg/s", "gravity m/s2", "gravity small", "accel g", "accel user"])
def test_unit_warnings(kwargs, match):
    arrays = {"gyro": Z5 + 0.1, **kwargs}
    with pytest.warns(TorchDeblurWarning, match=match):
        ImuLog(N5, **arrays)


def test_plausible_units_do_not_warn():
    ctx = no_warnings()
    try:
        make_log()
        ImuLog(N5, Z5 + 30.0, accel=Z5 + 5.7, gravity=Z5 + 0.577)  # 30 rad/s, |a| = 9.9, |g| = 1
    finally:
        ctx.__exit__(None, None, None)


# --------------------------------------------------------------------------------------------
# gaps, require_span, slice, shifted
# --------------------------------------------------------------------------------------------


def test_gaps_found_between_the_right_samples():
    log = make_log(n=100, gaps=[(30, 0.05), (70, 0.5)])
    gaps = log.gaps()
    assert gaps.shape == (2, 2)
    np.testing.assert_array_equal(np.searchsorted(log.time, gaps[:, 0]), [29, 69])
    np.testing.assert_allclose(gaps[:, 1] - gaps[:, 0], [0.06, 0.51])
    assert log.gaps(factor=10.0).shape == (1, 2)


def test_one_dropped_sample_is_not_a_gap_by_default():
    t = np.delete(np.arange(20) / 100.0, 7)
    log = ImuLog(t, np.zeros((19, 3)))
    assert DEFAULT_GAP_FACTOR > 2 and log.gaps().shape == (0, 2)
    assert log.gaps(factor=1.5).shape == (1, 2)


@pytest.mark.parametrize("factor, error", [(1.0, InputValueError), (0.5, InputValueError), (np.nan, InputValueError),
                                           ("2", InputTypeError)])
def test_gaps_factor_checked(factor, error):
    with pytest.raises(error, match="`factor`"):
        make_log().gaps(factor=factor)


GAP_LOG = dict(n=100, gaps=[(50, 0.2)])  # samples 0..0.49 s, hole 0.49 -> 0.70, then 0.70..1.19 s


@pytest.mark.parametrize("start, end", [(0.0, 0.49), (0.1, 0.2), (0.0, 0.0), (0.3, 0.49), (0.70, 0.75), (1.19, 1.19)])
def test_require_span_accepts_covered_windows(start, end):
    log = make_log(**GAP_LOG)
    log.require_span(start, end)
    log.slice(start, end).require_span(start, end)


@pytest.mark.parametrize("start, end, match", [
    (-0.01, 0.1, r"`exposure` \[-0.01, 0.1\] s is not covered by the IMU log, which spans \[0, 1.19\] s: it starts 0.01 s before"),
    (1.0, 1.5, r"is not covered.*ends 0.31 s after the last sample"),
    (-1.0, 2.0, r"starts 1 s before the first sample and ends 0.81 s after"),
    (0.4, 0.8, r"`exposure` \[0.4, 0.8\] s crosses a gap in the IMU log from 0.49 s to 0.7 s \(0.21 s, 21x"),
    (0.5, 0.6, r"crosses a gap"),
    (0.2, 0.1, r"is empty"),
])
def test_require_span_refuses(start, end, match):
    with pytest.raises(ExposureError, match=match):
        make_log(**GAP_LOG).require_span(start, end)


def test_require_span_names_the_window_and_the_clock():
    log = dataclasses.replace(make_log(), meta={"clock": "device clock, nanoseconds (as logged)"})
    with pytest.raises(ExposureError, match=r"`frame 7` \[5, 6\] s .*on its clock \(device clock, nanoseconds"):
        log.require_span(5.0, 6.0, name="frame 7")
    far = make_log().shifted(658938.984858)  # a clock far from zero keeps its milliseconds in the message
    with pytest.raises(ExposureError, match=r"\[658944.984858, 658945.984858\] s is not covered"):
        far.require_span(far.time[0] + 6.0, far.time[0] + 7.0)
    with pytest.raises(InputValueError, match="`frame 7 start` must be a finite number"):
        log.require_span(np.nan, 6.0, name="frame 7")
    with pytest.raises(InputTypeError, match="`exposure end` must be a real number"):
        log.require_span(0.0, "1")


@pytest.mark.parametrize("start, end, margin, expect", [
    (0.105, 0.125, 0.0, [0.10, 0.11, 0.12, 0.13]),
    (0.11, 0.12, 0.0, [0.11, 0.12]),
    (0.11, 0.12, 0.015, [0.09, 0.10, 0.11, 0.12, 0.13, 0.14]),
    (-5.0, 0.015, 0.0, [0.0, 0.01, 0.02]),
    (0.475, 9.0, 0.0, [0.47, 0.48, 0.49]),
])
def test_slice_keeps_the_samples_covering_the_window(start, end, margin, expect):
    log = make_log()
    part = log.slice(start, end, margin=margin)
    np.testing.assert_allclose(part.time, expect)
    np.testing.assert_array_equal(part.gyro, log.gyro[np.isin(log.time, part.time)])
    assert part.accel.shape == (len(expect), 3) and part.meta == log.meta and part.meta is not log.meta


@pytest.mark.parametrize("start, end, margin, error, match", [
    (2.0, 3.0, 0.0, ExposureError, "does not overlap"),
    (0.2, 0.1, 0.0, ExposureError, "is empty"),
    (0.1, 0.2, -0.1, InputValueError, "`margin` must be >= 0"),
])
def test_slice_refuses(start, end, margin, error, match):
    with pytest.raises(error, match=match):
        make_log().slice(start, end, margin=margin)


def test_shifted_moves_time_and_records_the_shift():
    log = make_log()
    moved = log.shifted(0.25).shifted(-0.05)
    np.testing.assert_allclose(moved.time, log.time + 0.2)
    np.testing.assert_array_equal(moved.gyro, log.gyro)
    assert moved.meta["time_shift"] == pytest.approx(0.2) and "time_shift" not in log.meta
    with pytest.raises(InputValueError, match="`dt` must be a finite number"):
        log.shifted(np.inf)


def test_derived_logs_do_not_repeat_unit_warnings():
    with pytest.warns(TorchDeblurWarning, match="deg/s"):
        log = ImuLog(N5, Z5 + 90.0)
    ctx = no_warnings()
    try:
        log.slice(0.0, 0.02).shifted(1.0)
    finally:
        ctx.__exit__(None, None, None)


# --------------------------------------------------------------------------------------------
# from_streams and sanitized
# --------------------------------------------------------------------------------------------


def test_from_streams_interpolates_other_rates_and_offsets():
    tg = 0.002 + np.arange(400) / 200.0  # gyro 200 Hz, 0.002 .. 1.997 s
    ta = 0.131 + np.arange(150) / 90.0  # accel 90 Hz, starts later
    tr = -0.5 + np.arange(110) / 50.0  # gravity 50 Hz, starts earlier, ends sooner (1.68 s)

    def lin(t):  # interpolated exactly
        return np.stack([9.0 + 0.5 * t, -2.0 * t, 1.0 + 0 * t], axis=1)

    def smooth(t):
        return np.stack([np.sin(3 * t), np.cos(2 * t), 0.5 + 0.1 * t], axis=1)

    log = ImuLog.from_streams(gyro=(tg, np.zeros((400, 3))), accel=(ta, lin(ta)), gravity=(tr, smooth(tr) / 1.2))
    assert log.time[0] >= ta[0] and log.time[-1] <= tr[-1]
    np.testing.assert_array_equal(log.time, tg[(tg >= ta[0]) & (tg <= tr[-1])])
    np.testing.assert_allclose(log.accel, lin(log.time), rtol=0, atol=1e-12)
    h = 1 / 50.0  # linear interpolation error <= h^2 / 8 max|f''| (= 9 for sin 3t)
    np.testing.assert_allclose(log.gravity, smooth(log.time) / 1.2, rtol=0, atol=h**2 / 8 * 9 / 1.2)
    assert log.meta["alignment"]["cropped"] == 400 - len(log)


def test_from_streams_keeps_exact_values_on_shared_timestamps():
    t = np.arange(30) / 100.0
    a = np.random.default_rng(0).normal(size=(30, 3)) + [0, 0, 9.8]
    log = ImuLog.from_streams(gyro=(t, np.zeros((30, 3))), accel=(t, a))
    np.testing.assert_array_equal(log.accel, a)


def test_from_streams_does_not_bridge_a_gap_of_another_stream():
    tg = np.arange(300) / 100.0
    ta = np.concatenate([np.arange(100) / 100.0, 2.0 + np.arange(100) / 100.0])  # accel hole 0.99 -> 2.0 s
    a = np.tile([0.0, 0.0, 9.8], (200, 1))
    log = ImuLog.from_streams(gyro=(tg, np.zeros((300, 3))), accel=(ta, a))
    assert not np.any((log.time > 0.99) & (log.time < 2.0))
    assert log.meta["alignment"]["dropped_in_gaps"] == 100
    np.testing.assert_allclose(log.gaps(), [[0.99, 2.0]])
    with pytest.raises(ExposureError, match="crosses a gap"):
        log.require_span(0.5, 1.5)


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(gyro=(np.arange(5.0), Z5), accel=(np.arange(5.0) + 10, Z5 + 9.8)), InputValueError,
     r"the streams do not overlap in time: `gyro` spans \[0, 4\] s, `accel` spans \[10, 14\] s"),
    (dict(gyro=(np.arange(5.0), Z5), gravity=(np.array([0.5, 0.7]), np.ones((2, 3)) * 0.577)), InputValueError,
     r"no `gyro` sample lies in the span \[0.5, 0.7\] s"),
    (dict(gyro=(np.arange(5.0), Z5), accel=(np.array([0, 2, 1, 3, 4.0]), Z5 + 9.8)), InputValueError,
     r"`accel\[0\]` must be strictly increasing"),
    (dict(gyro=(np.arange(5.0), Z5), accel=(np.arange(5.0), np.zeros((5, 2)))), ShapeError, r"`accel\[1\]` must have shape"),
    (dict(gyro=np.zeros((5, 4))), InputTypeError, r"`gyro` must be a pair \(time, values\)"),
    (dict(gyro=(np.arange(5.0), Z5), gap_factor=1.0), InputValueError, r"`gap_factor` must be > 1"),
])
def test_from_streams_refuses(kwargs, error, match):
    with pytest.raises(error, match=match):
        ImuLog.from_streams(**kwargs)


def test_sanitized_sorts_drops_and_says_how_many():
    t = np.array([0.0, 0.02, 0.01, 0.03, 0.03, 0.04])
    w = np.arange(18.0).reshape(6, 3) / 10
    w[5, 1] = np.nan
    with pytest.warns(TorchDeblurWarning, match=r"dropped 1 row\(s\) with NaN/Inf, sorted 1 out-of-order timestamp\(s\), "
                                                 r"dropped 1 duplicated timestamp\(s\).*4 of 6 samples remain"):
        log = ImuLog.sanitized(t, w, meta={"x": 1})
    np.testing.assert_array_equal(log.time, [0.0, 0.01, 0.02, 0.03])
    np.testing.assert_array_equal(log.gyro, w[[0, 2, 1, 3]])  # the first of the duplicates kept
    assert log.meta["repair"]["duplicates"] == 1 and log.meta["x"] == 1


def test_sanitized_clean_input_is_silent_and_all_nan_refused():
    ctx = no_warnings()
    try:
        assert len(ImuLog.sanitized(N5, Z5)) == 5
    finally:
        ctx.__exit__(None, None, None)
    with pytest.raises(InputValueError, match="no valid sample remains"):
        ImuLog.sanitized(N5, Z5 + np.nan)


# --------------------------------------------------------------------------------------------
# generic CSV
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("accel, gravity", [(False, False), (True, False), (True, True)])
def test_csv_round_trip_is_exact(tmp_path, accel, gravity):
    log = make_log(n=37, rate=97.3, accel=accel, gravity=gravity)
    back = read_imu(log.to_csv(tmp_path / "log.csv"))
    np.testing.assert_array_equal(back.time, log.time)
    np.testing.assert_array_equal(back.gyro, log.gyro)
    for name in ("accel", "gravity"):
        mine, theirs = getattr(log, name), getattr(back, name)
        assert (mine is None) == (theirs is None)
        if mine is not None:
            np.testing.assert_array_equal(theirs, mine)
    assert back.meta["format"] == "csv" and back.meta["time_origin"] == 0.0


def test_csv_time_stays_on_the_files_clock_and_columns_matched_by_name(tmp_path):
    path = tmp_path / "any.txt"
    path.write_text(" Gyro_Z ,note,TIME,gyro_y,gyro_x\n0.3,a,1000.5,0.2,0.1\n0.6,b,1000.52,0.5,0.4\n\n")
    log = read_imu(path, format="csv")
    np.testing.assert_array_equal(log.gyro, [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    assert log.time.tolist() == [1000.5, 1000.52]
    assert log.time_base == 1000.5 and log.elapsed.tolist() == [0.0, 1000.52 - 1000.5]
    assert log.meta["time_origin"] == 1000.5 and log.meta["ignored_columns"] == ["note"]
    assert read_imu(path).meta["format"] == "csv"  # detected from the header


HEAD = "time,gyro_x,gyro_y,gyro_z"
BAD_CSV = [
    ("", r"empty file"),
    ("\n\n", r"empty file"),
    (HEAD + "\n", r"no data rows after the header"),
    ("time,gyro_x,gyro_y\n0,1,2\n", r"missing column\(s\) 'gyro_z' in the header; found 'time', 'gyro_x', 'gyro_y'"),
    (HEAD + ",accel_x\n0,0,0,0,9\n", r"missing column\(s\) 'accel_y', 'accel_z'"),
    ("\n" + HEAD + ",gyro_x\n0,0,0,0,0\n", r"line 2: column 'gyro_x' appears twice"),
    (HEAD + "\n0,0,0,0\n0.01,0,abc,0\n", r"log.csv, line 3, column 'gyro_y': 'abc' is not a number"),
    (HEAD + "\n0,0,0,0\n0.01,0,,0\n", r"line 3, column 'gyro_y': empty value"),
    (HEAD + "\n0,0,0,0\n0.01,0,0\n", r"log.csv, line 3: expected 4 fields \(time, gyro_x, gyro_y, gyro_z\), got 3 \(truncated row\?\)"),
    (HEAD + "\n0,0,0,0\n0.01,0,0,0,5\n", r"line 3: expected 4 fields.*got 5 \(extra fields\?\)"),
    (HEAD + "\n0,0,0,0\n0.01,nan,0,0\n", r"log.csv, line 3: non-finite gyro sample.*repair=True"),
    (HEAD + "\n0,0,0,0\n0.01,1e400,0,0\n", r"line 3: non-finite gyro sample"),
    (HEAD + "\n0,0,0,0\n0,1,1,1\n", r"line 3: timestamp is the same as that of line 2 \(duplicated"),
    (HEAD + "\n0,0,0,0\n0.02,0,0,0\n\n0.01,0,0,0\n", r"line 5: timestamp is before that of line 3 \(unsorted"),
]


@pytest.mark.parametrize("text, match", BAD_CSV, ids=[m[:30] for _, m in BAD_CSV])
def test_csv_parse_errors_name_file_line_and_column(tmp_path, text, match):
    path = tmp_path / "log.csv"
    path.write_text(text)
    with pytest.raises(ImuFormatError, match=match):
        read_imu(path, format="csv")


def test_binary_file_is_a_format_error(tmp_path):
    path = tmp_path / "log.csv"
    path.write_bytes(HEAD.encode() + b"\n\xff\xfe\x00\x01")
    with pytest.raises(ImuFormatError, match="not a UTF-8 text file"):
        read_imu(path)


def test_csv_repair_sorts_and_drops_with_a_warning(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text(HEAD + "\n0,0,0,0\n0.02,2,0,0\n0.01,1,0,0\n0.01,9,0,0\n0.03,nan,0,0\n0.04,4,0,0\n")
    with pytest.warns(TorchDeblurWarning, match=r"log.csv \(gyro\): dropped 1 row\(s\) with NaN/Inf, sorted 1 .* dropped 1 dup"):
        log = read_imu(path, repair=True)
    np.testing.assert_allclose(log.time, [0.0, 0.01, 0.02, 0.04])
    np.testing.assert_array_equal(log.gyro[:, 0], [0, 1, 2, 4])


@pytest.mark.parametrize("call, error, match", [
    (lambda p: read_imu(p / "missing.csv"), FileNotFoundError, "IMU log not found"),
    (lambda p: read_imu(p, format="mp4"), InputValueError, r"`format` must be one of 'csv', 'sensorlogger'"),
    (lambda p: read_imu(3), InputTypeError, r"`path` must be a str or path"),
    (lambda p: read_imu(p, format="csv"), ImuFormatError, r"is a folder; format 'csv' reads a single file"),
    (lambda p: read_imu(p), ImuFormatError, r"cannot tell the format of this folder"),
    (lambda p: read_imu(p, format="sensorlogger"), ImuFormatError, r"not a Sensor Logger recording \(no Gyroscope.csv\)"),
    (lambda p: read_imu(p, format="android"), ImuFormatError, r"no gyroscope.txt in the folder"),
    (lambda p: read_imu(p / "x.csv", repair=1), InputTypeError, r"`repair` must be a bool"),
])
def test_read_imu_argument_errors(tmp_path, call, error, match):
    (tmp_path / "x.csv").write_text(HEAD + "\n0,0,0,0\n")
    with pytest.raises(error, match=match):
        call(tmp_path)


# --------------------------------------------------------------------------------------------
# Gyroflow gcsv
# --------------------------------------------------------------------------------------------

GCSV = """GYROFLOW IMU LOG
version,1.3
id,custom_logger_name
orientation,YxZ
note,development_test, with a comma
frame_readout_time,15.23
tscale,0.001
gscale,0.00122173047
ascale,0.00048828125
t,gx,gy,gz,ax,ay,az
0,39,86,183,-1137,-15689,-2986
1,56,100,202,-1179,-15694,-2887
2,63,108,218,-1247,-15702,-2794
"""


def test_gcsv_scales_applied_orientation_recorded(tmp_path):
    path = tmp_path / "clip.gcsv"
    path.write_text(GCSV)
    log = read_imu(path)
    np.testing.assert_allclose(log.time, [0.0, 0.001, 0.002])
    np.testing.assert_allclose(log.gyro[1], np.array([56, 100, 202]) * 0.00122173047)
    np.testing.assert_allclose(log.accel[2], np.array([-1247, -15702, -2794]) * 0.00048828125 * G0)
    assert np.linalg.norm(log.accel[0]) == pytest.approx(G0 * 7.87, rel=0.01)
    assert log.meta["format"] == "gcsv" and log.meta["orientation"] == "YxZ" and not log.meta["orientation_applied"]
    np.testing.assert_array_equal(log.meta["orientation_matrix"], gcsv_orientation_matrix("YxZ"))
    assert log.meta["header"]["note"] == "development_test, with a comma"
    assert log.meta["header"]["frame_readout_time"] == "15.23"


def test_gcsv_detected_by_content_and_gyro_only(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("CAMERA IMU LOG\nversion,1.3\nid,x\norientation,XYZ\ntscale,0.000001\ngscale,0.5\n"
                    "t,gx,gy,gz\n1000,1,2,3\n3000,2,4,6\n")
    log = read_imu(path)
    assert log.meta["format"] == "gcsv" and log.accel is None
    np.testing.assert_allclose(log.time, [0.001, 0.003])
    np.testing.assert_allclose(log.gyro, [[0.5, 1.0, 1.5], [1.0, 2.0, 3.0]])
    assert log.meta["time_origin"] == pytest.approx(0.001)


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace("GYROFLOW IMU LOG", "SOMETHING ELSE"), r"line 1: expected 'GYROFLOW IMU LOG'"),
    (lambda s: s.replace("gscale,0.00122173047\n", ""), r"missing header line 'gscale,<scale>'"),
    (lambda s: s.replace("ascale,0.00048828125\n", ""), r"missing header line 'ascale,<scale>'"),
    (lambda s: s.replace("tscale,0.001", "tscale,-1"), r"header 'tscale' must be a positive number, got '-1'"),
    (lambda s: s.replace("orientation,YxZ", "orientation,YXX"), r"header 'orientation': `orientation` must be three"),
    (lambda s: s.split("t,gx")[0], r"no column header line"),
    (lambda s: s.replace("1,56,100,202", "1,56,1OO,202"), r"clip.gcsv, line 12, column 'gy': '1OO' is not a number"),
    (lambda s: s.replace("2,63,108,218,-1247,-15702,-2794", "2,63,108"), r"line 13: expected 7 fields"),
])
def test_gcsv_errors(tmp_path, edit, match):
    path = tmp_path / "clip.gcsv"
    path.write_text(edit(GCSV))
    with pytest.raises(ImuFormatError, match=match):
        read_imu(path, format="gcsv")


@pytest.mark.parametrize("s, matrix, det", [
    ("XYZ", np.eye(3), 1.0),
    ("xyz", -np.eye(3), -1.0),
    ("YxZ", [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], 1.0),
    ("xzY", [[-1, 0, 0], [0, 0, -1], [0, 1, 0]], -1.0),  # Gyroflow's default: a mirror
    ("ZXY", [[0, 0, 1], [1, 0, 0], [0, 1, 0]], 1.0),
    ("YXZ", [[0, 1, 0], [1, 0, 0], [0, 0, 1]], -1.0),
])
def test_gcsv_orientation_matrix(s, matrix, det):
    m = gcsv_orientation_matrix(s)
    np.testing.assert_array_equal(m, matrix)
    raw = np.array([1.0, 2.0, 3.0])
    out = m @ raw
    for i, c in enumerate(s):  # out[i] = +-raw[axis named by letter i]
        assert out[i] == (1 if c.isupper() else -1) * raw["xyz".index(c.lower())]
    assert np.linalg.det(m) == pytest.approx(det)


@pytest.mark.parametrize("s", ["XY", "XXY", "XYW", "xyzz", ""])
def test_gcsv_orientation_matrix_refuses(s):
    with pytest.raises(InputValueError, match="`orientation` must be three letters"):
        gcsv_orientation_matrix(s)


# --------------------------------------------------------------------------------------------
# Android text, Sensor Logger folders, MATLAB (synthetic cases)
# --------------------------------------------------------------------------------------------


def test_android_header_line_is_skipped_and_detected(tmp_path):
    path = tmp_path / "gyro.txt"
    path.write_text("t_ns wx wy wz\n1000000000 0.1 0.2 0.3\n1010000000 0.1 0.2 0.3\n")
    log = read_imu(path)
    assert log.meta["format"] == "android" and len(log) == 2 and log.meta["accel_convention"] is None


def test_android_folder_with_streams_on_different_timestamps(tmp_path):
    tg = 5_000_000_000 + np.arange(50) * 10_000_000  # 100 Hz, ns
    ta = tg[3:40] + 2_500_000
    (tmp_path / "gyroscope.txt").write_text("# t_ns wx wy wz\n" + "".join(f"{t} 0.1 -2.5E-2 3e-3\n" for t in tg))
    (tmp_path / "accelerometer.txt").write_text("".join(f"{t}\t{1e-9 * t:.12f}\t0\t9.8\n" for t in ta))
    log = read_imu(tmp_path)
    assert log.meta["format"] == "android" and log.meta["time_origin_ns"] == int(tg[4])
    assert log.meta["raw_samples"] == {"gyro": 50, "accel": 37}
    np.testing.assert_allclose(log.time, tg[4:40] * 1e-9, rtol=0, atol=1e-15)
    assert log.elapsed.tolist() == ((tg[4:40] - tg[0]) * 1e-9).tolist()  # exact from the integers, from the earliest sample
    np.testing.assert_allclose(log.gyro[0], [0.1, -0.025, 0.003])
    np.testing.assert_allclose(log.accel[:, 0], tg[4:40] * 1e-9, atol=1e-9)  # x = t, interpolated


@pytest.mark.parametrize("name, text, match", [
    ("accelerometer.txt", "1 2 3 4\n", r"looks like an accelerometer file"),
    ("gyro.txt", "1000 0 0 0\n2000 0 0 0\n", r"do not look like nanoseconds"),
    ("gyro.txt", "0.00 0 0 0\n0.01 0 0 0\n", r"line 2, column 't_ns': '0.01' is not a whole number of nanoseconds"),
    ("gyro.txt", "10000000 0 0\n", r"expected 4 fields \(t_ns, x, y, z\), got 3"),
    ("gyro.txt", "10000000 0 0 0\n20000000 0 0\n", r"gyro.txt, line 2: expected 4 fields, got 3 \(truncated"),
    ("gyro.txt", "10000000 0 0 0\n2e7x 0 0 0\n", r"line 2, column 't_ns': '2e7x' is not a number"),
    ("gyro.txt", "1e7x 0 0 0\n2e7 0 0 0\n", r"line 1, column 't_ns': '1e7x' is not a number"),  # not a header
    ("gyro.txt", "10000000 0 0 0\n" + "9" * 30 + " 0 0 0\n", r"line 2, column 't_ns': timestamp .* out of range"),
])
def test_android_errors(tmp_path, name, text, match):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ImuFormatError, match=match):
        read_imu(path, format="android")


def _copy_sensorlogger(shared_data, tmp_path, names):
    for name in names:
        (tmp_path / name).write_bytes((shared_data / SENSORLOGGER / name).read_bytes())
    return tmp_path


def test_sensorlogger_without_gravity_uses_uncalibrated_accel(shared_data, tmp_path):
    folder = _copy_sensorlogger(shared_data, tmp_path, ["Gyroscope.csv", "AccelerometerUncalibrated.csv"])
    log = read_imu(folder)
    assert log.gravity is None and log.meta["accel_source"].startswith("AccelerometerUncalibrated")
    assert np.median(np.linalg.norm(log.accel, axis=1)) == pytest.approx(G0, rel=0.05)


def test_sensorlogger_user_acceleration_alone_is_left_out(shared_data, tmp_path):
    folder = _copy_sensorlogger(shared_data, tmp_path, ["Gyroscope.csv", "Accelerometer.csv"])
    with pytest.warns(TorchDeblurWarning, match="user acceleration .* Gravity.csv is missing"):
        log = read_imu(folder)
    assert log.accel is None and len(log) == 644


def test_matlab_without_mat_io_says_how_to_install(tmp_path, monkeypatch):
    path = tmp_path / "log.mat"
    path.write_bytes(b"MATLAB 5.0 MAT-file")
    monkeypatch.setitem(sys.modules, "matio", None)
    with pytest.raises(ImportError, match="pip install mat-io"):
        read_imu(path)


def test_matlab_corrupt_file_is_a_format_error(tmp_path):
    pytest.importorskip("matio")
    path = tmp_path / "log.mat"
    path.write_bytes(b"MATLAB 5.0 MAT-file, garbage")
    with pytest.raises(ImuFormatError, match=r"log.mat: could not read the MAT-file"):
        read_imu(path)


@pytest.mark.parametrize("variables, match", [
    ({"Acceleration": np.zeros((3, 3))}, r"no 'AngularVelocity' timetable .*found Acceleration"),
    ({"AngularVelocity": np.zeros((3, 3))}, r"variable 'AngularVelocity': expected a timetable, got ndarray"),
])
def test_matlab_without_timetables_is_a_format_error(tmp_path, variables, match):
    pytest.importorskip("matio")
    scipy_io = pytest.importorskip("scipy.io")
    path = tmp_path / "log.mat"
    scipy_io.savemat(path, variables)
    with pytest.raises(ImuFormatError, match=match):
        read_imu(path)


# --------------------------------------------------------------------------------------------
# real files in ../shared/data
# --------------------------------------------------------------------------------------------


def _raw_csv(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def test_real_sensorlogger_iphone(shared_data):
    folder = shared_data / SENSORLOGGER
    log = read_imu(folder)
    assert log.meta["format"] == "sensorlogger" and "iOS signs flipped" in log.meta["accel_convention"]
    assert len(log) == 644 and log.meta["raw_samples"] == {"gyro": 644, "gravity": 644, "accel": 644}
    assert log.rate == pytest.approx(100.44, abs=0.01) and log.duration == pytest.approx(6.40, abs=0.01)
    assert log.gaps().shape == (0, 2)
    gyro, user, grav = (_raw_csv(folder / f) for f in ("Gyroscope.csv", "Accelerometer.csv", "Gravity.csv"))
    # the file's columns are z, y, x; ImuLog's are x, y, z
    np.testing.assert_array_equal(log.gyro, np.stack([gyro["x"], gyro["y"], gyro["z"]], axis=1))
    assert log.gyro[0].tolist() == [-0.10128974169492722, -0.060414720326662064, -0.017933044582605362]
    np.testing.assert_array_equal(log.time, gyro["seconds_elapsed"])  # the app's own clock, as written
    # iOS reports minus the specific force: the reader flips accel and gravity, so that
    # accel - g0 * gravity is the user acceleration with the device's true sign
    total = np.stack([user[a] + grav[a] for a in "xyz"], axis=1)
    np.testing.assert_allclose(log.accel, -total, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.gravity * G0, -np.stack([grav[a] for a in "xyz"], axis=1), rtol=0, atol=1e-12)
    lin = log.accel - G0 * log.gravity
    np.testing.assert_allclose(lin, -np.stack([user[a] for a in "xyz"], axis=1), rtol=0, atol=1e-12)
    assert np.median(log.accel[:, 2]) > 0  # lying roughly face-up: the specific force points up (+z)
    norms = np.linalg.norm(log.gravity, axis=1)  # iOS gravity is 1 g in norm
    assert np.median(norms) == pytest.approx(1.0, abs=1e-3) and np.all(np.abs(norms - 1) < 0.01)
    assert log.meta["unix_origin"] + log.time[0] == pytest.approx(1662982563.1867617, abs=1e-6)
    assert log.meta["device"]["device name"] == "iPhone 12 mini"


def test_real_handheld_android_d1(shared_data):
    log = read_imu(shared_data / "handheld_android" / "D1")
    assert log.meta["format"] == "android" and len(log) == 6718
    assert log.rate == pytest.approx(100.03, abs=0.01) and log.duration == pytest.approx(67.150451067, abs=1e-9)
    assert log.meta["time_origin_ns"] == 1218994713625
    np.testing.assert_array_equal(log.gyro[0], [-0.00117, 0.05666, -0.00286])
    np.testing.assert_array_equal(log.accel[0], [7.72369, 0.10295, 5.43723])
    np.testing.assert_array_equal(log.gyro[-1], [-0.00862, 0.18982, -0.05826])
    np.testing.assert_allclose(log.accel.mean(axis=0), [7.37, -0.20, 5.69], atol=0.01)
    assert log.gaps().shape == (0, 2)
    assert np.median(np.linalg.norm(log.accel, axis=1)) == pytest.approx(9.4, abs=0.2)


def test_real_phone_shake_gyro_and_its_gap(shared_data):
    log = read_imu(shared_data / "phone_shake_gyro" / "gyro_train.txt")
    assert len(log) == 39116 and log.accel is None and log.gravity is None
    assert log.rate == pytest.approx(210.19, abs=0.01) and log.duration == pytest.approx(186.4, abs=0.01)
    np.testing.assert_array_equal(log.gyro[0], [0.28435755, -0.18906265, 0.13545926])
    gaps = log.gaps()
    assert gaps.shape == (1, 2)
    assert gaps[0, 1] - gaps[0, 0] == pytest.approx(0.0256, abs=1e-4)
    assert np.searchsorted(log.time, gaps[0, 0]) == 38774
    with pytest.raises(ExposureError, match="crosses a gap"):
        log.require_span(gaps[0, 0] - 0.01, gaps[0, 1] + 0.01)
    log.require_span(gaps[0, 0] - 0.05, gaps[0, 0])


def test_real_matlab_mobile_control(shared_data):
    pytest.importorskip("matio")
    log = read_imu(shared_data / "matlab_mobile" / "control100hz.mat")
    assert log.meta["format"] == "matlab" and len(log) == 2140
    assert log.meta["raw_samples"] == {"gyro": 2140, "accel": 2140} and log.meta["ignored_streams"] == ["Orientation"]
    assert log.rate == pytest.approx(1 / 0.009, rel=1e-9) and log.duration == pytest.approx(19.251, abs=1e-9)
    assert log.meta["time_origin_ns"] == int(np.datetime64("2020-12-12T15:47:30.364", "ns").astype(np.int64))
    np.testing.assert_allclose(log.gyro[0], [-0.004578, 0.002441, -0.001221], atol=1e-6)
    np.testing.assert_allclose(log.accel[0], [-0.056896, 0.081451, 9.938271], atol=1e-6)
    np.testing.assert_allclose(log.accel.mean(axis=0), [-0.04, 0.08, 9.94], atol=0.01)
    assert np.all(log.gyro.std(axis=0) < 0.003)  # phone at rest: noise floor
    assert log.gaps().shape == (0, 2)


@pytest.mark.parametrize("rel, fmt", [
    (SENSORLOGGER, "sensorlogger"),
    (SENSORLOGGER + "/Gyroscope.csv", "sensorlogger"),
    ("handheld_android/D1", "android"),
    ("handheld_android/D1/gyroscope.txt", "android"),
    ("phone_shake_gyro/gyro_train.txt", "android"),
    ("matlab_mobile/control100hz.mat", "matlab"),
])
def test_real_format_detection_matches_explicit_format(shared_data, rel, fmt):
    if fmt == "matlab":
        pytest.importorskip("matio")
    detected, named = read_imu(shared_data / rel), read_imu(shared_data / rel, format=fmt)
    assert detected.meta["format"] == fmt and fmt in IMU_FORMATS
    np.testing.assert_array_equal(detected.gyro, named.gyro)


# --------------------------------------------------------------------------------------------
# property tests
# --------------------------------------------------------------------------------------------

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-50, 50)


@st.composite
def imu_arrays(draw):
    n = draw(st.integers(0, 6))
    shape = st.sampled_from([(n, 3), (n, 3), (n,), (n, 2), (n + 1, 3), (n, 3, 1)])
    sorted_time = st.lists(st.floats(-1e6, 1e6), min_size=n, max_size=n, unique=True).map(lambda v: np.array(sorted(v)))
    time = draw(sorted_time | hnp.arrays(np.float64, st.sampled_from([(n,), (n, 1)]), elements=ANY_FLOAT))
    gyro = draw(hnp.arrays(np.float64, shape, elements=ANY_FLOAT) | hnp.arrays(np.float64, (n, 3), elements=st.floats(-5, 5)))
    accel = draw(st.none() | hnp.arrays(np.float64, shape, elements=ANY_FLOAT))
    gravity = draw(st.none() | hnp.arrays(np.float64, shape, elements=ANY_FLOAT))
    return dict(time=time, gyro=gyro, accel=accel, gravity=gravity)


@settings(max_examples=100, deadline=None)
@given(imu_arrays())
def test_random_arrays_construct_or_raise_a_library_error(arrays):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        try:
            log = ImuLog(**arrays)
        except TorchDeblurError:
            return
    assert np.all(np.isfinite(log.time)) and np.all(np.diff(log.time) > 0)
    assert log.gyro.shape == (len(log), 3)


def _base_text(kind, rows):
    if kind == "csv":
        return "time,gyro_x,gyro_y,gyro_z,accel_x,accel_y,accel_z\n" + "".join(
            f"{0.01 * i!r},{w[0]!r},{w[1]!r},{w[2]!r},{w[3]!r},{w[4]!r},{9.8 + w[5]!r}\n" for i, w in enumerate(rows))
    if kind == "android":
        return "".join(f"{10_000_000 * (i + 1)} {w[0]!r} {w[1]:.7E} {w[2]!r}\n" for i, w in enumerate(rows))
    return GCSV.split("t,gx")[0] + "t,gx,gy,gz,ax,ay,az\n" + "".join(
        f"{i},{int(w[0] * 100)},{int(w[1] * 100)},{int(w[2] * 100)},0,0,{2048 + int(w[5])}\n" for i, w in enumerate(rows))


@st.composite
def mutated_logs(draw):
    kind = draw(st.sampled_from(["csv", "android", "gcsv"]))
    rows = draw(st.lists(st.lists(st.floats(-3, 3), min_size=6, max_size=6), min_size=1, max_size=6))
    lines = _base_text(kind, rows).split("\n")
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        how = draw(st.sampled_from(["truncate", "text", "huge", "drop", "duplicate", "swap"]))
        sep = " " if kind == "android" else ","
        fields = lines[i].split(sep)
        j = draw(st.integers(0, max(len(fields) - 1, 0)))
        if how == "truncate":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
        elif how in ("text", "huge"):
            fields[j] = draw(st.text(max_size=8)) if how == "text" else draw(st.sampled_from(
                ["1e400", "-1e400", "1e308", "-1e308", "9" * 400, "nan", "inf", "-0", "1e-320", "0x10"]))
            lines[i] = sep.join(fields)
        elif how == "drop":
            del lines[i]
        elif how == "duplicate":
            lines.insert(i, lines[i])
        elif len(lines) > 1:
            k = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[k] = lines[k], lines[i]
        if not lines:
            lines = [""]
    fmt = draw(st.sampled_from([None, kind]))
    return kind, fmt, draw(st.booleans()), "\n".join(lines)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("mutated")


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=mutated_logs())
def test_mutated_files_read_or_raise_a_library_error(scratch, case):
    kind, fmt, repair, text = case
    path = scratch / {"csv": "log.csv", "android": "gyro.txt", "gcsv": "log.gcsv"}[kind]
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TorchDeblurWarning)
        try:
            log = read_imu(path, format=fmt, repair=repair)
        except TorchDeblurError:
            return
    assert np.all(np.diff(log.time) > 0) and np.all(np.diff(log.elapsed) > 0)
    assert log.time[0] == log.meta["time_origin"]
    assert np.all(np.isfinite(log.gyro)) and log.gyro.shape == (len(log), 3)


# ----- a CSV of the user's own: columns and time unit -----

EXPORT = "timestamp, a_x, a_y, a_z, alpha_x, alpha_y, alpha_z\n"
EXPORT_COLUMNS = {"time": "timestamp", "gyro": ["alpha_x", "alpha_y", "alpha_z"], "accel": ["a_x", "a_y", "a_z"]}


def test_a_renamed_column_csv_reads_through_columns_on_its_own_clock(tmp_path):
    """The iPhone export's header, times on the camera clock (658938.98 s): nothing renamed, nothing re-based."""
    path = tmp_path / "imu.csv"
    path.write_text(EXPORT + "658938.984858125, -8.2, 0.1, -4.5, -0.07, -0.12, 0.01\n"
                             "658938.994837125, -8.3, 0.2, -4.8, -0.06, -0.21, 0.05\n")
    log = read_imu(path, columns=EXPORT_COLUMNS)
    assert log.time.tolist() == [658938.984858125, 658938.994837125] and log.meta["time_origin"] == 658938.984858125
    np.testing.assert_array_equal(log.gyro, [[-0.07, -0.12, 0.01], [-0.06, -0.21, 0.05]])
    np.testing.assert_array_equal(log.accel, [[-8.2, 0.1, -4.5], [-8.3, 0.2, -4.8]])
    assert log.elapsed[1] == pytest.approx(0.009979, abs=1e-9) and log.meta["columns"]["gyro"] == ["alpha_x", "alpha_y", "alpha_z"]
    with pytest.raises(ImuFormatError, match=r"missing column\(s\) 'time'.*found 'timestamp', 'a_x'.*columns=.*--columns"):
        read_imu(path)
    ms = tmp_path / "ms.csv"
    ms.write_text("t_ms,wx,wy,wz\n1000,0.1,0.2,0.3\n1010,0.4,0.5,0.6\n")
    log = read_imu(ms, columns={"time": "T_MS", "gyro": ["WX", "wy", "wz"]}, time_unit="ms")  # any case
    assert log.time.tolist() == [1.0, 1.01]
    ns = tmp_path / "ns.csv"
    ns.write_text("t,wx,wy,wz\n1700000000000000000,0.1,0.2,0.3\n1700000000010000001,0.4,0.5,0.6\n")
    log = read_imu(ns, columns={"time": "t", "gyro": ["wx", "wy", "wz"]}, time_unit="ns")
    assert log.elapsed.tolist() == [0.0, 10000001 * 1e-9] and log.meta["time_origin_ns"] == 1700000000000000000  # to the ns


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(columns={"time": "timestamp", "gyro": ["alpha_x", "alpha_y", "alpha_q"]}), ImuFormatError,
     r"`columns\['gyro'\]` names 'alpha_q', not in the header; found 'timestamp', 'a_x'"),
    (dict(columns={"time": "stamp", "gyro": ["alpha_x", "alpha_y", "alpha_z"]}), ImuFormatError, r"`columns\['time'\]` names 'stamp'"),
    (dict(columns={"gyro": "alpha_x"}), InputValueError, r"`columns\['gyro'\]` must be three column names"),
    (dict(columns={"rotation": ["a", "b", "c"]}), InputValueError, r"`columns` has unknown key\(s\) \['rotation'\]"),
    (dict(columns=["timestamp"]), InputTypeError, "`columns` must be a mapping"),
    (dict(columns=EXPORT_COLUMNS, time_unit="m/s"), InputValueError, r"`time_unit` must be one of 's', 'ms', 'us', 'ns'"),
    (dict(columns=EXPORT_COLUMNS, time_unit="minutes"), InputValueError, "`time_unit`"),
])
def test_bad_columns_and_units_name_the_argument(tmp_path, kwargs, error, match):
    path = tmp_path / "imu.csv"
    path.write_text(EXPORT + "1.0, 0, 0, 9.8, 0.1, 0.2, 0.3\n1.01, 0, 0, 9.8, 0.1, 0.2, 0.3\n")
    with pytest.raises(error, match=match):
        read_imu(path, **kwargs)


def test_columns_are_for_the_generic_csv_only(tmp_path):
    (tmp_path / "gyroscope.txt").write_text("1000000000 0.1 0.2 0.3\n1010000000 0.1 0.2 0.3\n")
    with pytest.raises(InputValueError, match="`columns` applies to the generic CSV"):
        read_imu(tmp_path, columns=EXPORT_COLUMNS)
    with pytest.raises(InputValueError, match="`time_unit` applies to the generic CSV"):
        read_imu(tmp_path, time_unit="ns")
