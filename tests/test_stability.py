"""Stiff and extreme cases (DESIGN section 9), each with its expected behaviour.

The cases live in ``scripts/stability_report.py`` (:data:`CASES`), shared with the stability
report and imported here as the module ``stability_report`` (``scripts/`` is on the test path,
``pythonpath`` in ``pyproject.toml``): a case either raises one of the library's errors with a
message naming what is wrong (``pytest.raises(..., match=...)``) or returns finite output whose
error against a stated reference stays within its bound, and (where dtype enters) whose float32
and float64 runs agree within ``dtype_bound``.
"""

from __future__ import annotations

import contextlib

import pytest
import torch

import stability_report as report
from torchdeblur.errors import TorchDeblurError, TorchDeblurWarning

CASES = report.CASES

pytestmark = pytest.mark.usefixtures("one_thread")


def _params():
    return [
        pytest.param(c, id=c.name, marks=[pytest.mark.xfail(reason=c.xfail, strict=False)] if c.xfail else [])
        for c in CASES
    ]


def _expect_warning(case):
    return pytest.warns(case.warns, match=case.warn_match) if case.warns else contextlib.nullcontext()


@pytest.mark.parametrize("case", _params())
def test_case(case):
    if case.raises is not None:
        # unexpected library warnings are errors here (pyproject's filterwarnings), so a
        # warning before the error fails the test too
        with _expect_warning(case), pytest.raises(case.raises, match=case.match) as info:
            case.run(torch.float32)
        assert isinstance(info.value, TorchDeblurError), "library errors derive from TorchDeblurError"
        return
    with _expect_warning(case):
        result = case.run(torch.float32)
    assert isinstance(result, report.Result)
    for value in (result.output, *result.extra):
        assert report.finite(value), f"{case.name}: NaN/Inf in the output"
    assert result.error <= case.bound, (
        f"{case.name}: error {result.error:.3g} against {case.reference} exceeds the bound {case.bound:.3g}")
    if case.dtype_bound is not None:
        with _expect_warning(case):
            result64 = case.run(torch.float64)
        diff = report.float_difference(result.output, result64.output)
        assert diff <= case.dtype_bound, f"{case.name}: float32 vs float64 differ by {diff:.3g} > {case.dtype_bound:.3g}"


# DESIGN section 9, item by item: the cases that cover it (each must exist)
SECTION_9 = {
    "rotation rates up to 10 rad/s": ["motion/rate-10rad/s-pan", "motion/rate-10rad/s-3-axes-so3",
                                      "motion/rate-10rad/s-blur-vs-exact", "motion/rate-10rad/s-behind-camera"],
    "exposure shorter than one IMU interval": ["motion/exposure-shorter-than-imu-interval", "motion/exposure-zero-length",
                                               "motion/homographies-at-one-instant-with-translation"],
    "exposure of several seconds": ["motion/exposure-several-seconds", "motion/exposure-several-seconds-handshake",
                                    "motion/too-many-integration-substeps"],
    "a single sample in the exposure": ["motion/single-sample-in-exposure", "motion/log-with-one-sample-instant",
                                        "motion/log-with-one-sample-window"],
    "duplicated timestamps": ["motion/duplicated-timestamps", "motion/duplicated-unsorted-repaired",
                              "motion/near-duplicate-timestamps"],
    "unsorted timestamps": ["motion/unsorted-timestamps", "motion/duplicated-unsorted-repaired"],
    "jittered timestamps": ["motion/jittered-timestamps"],
    "gaps": ["motion/gap-in-exposure", "motion/gap-beside-exposure"],
    "NaN/Inf samples": ["motion/nan-gyro-sample", "motion/inf-accel-sample", "motion/nan-sample-in-file",
                        "motion/nan-sample-in-file-repaired"],
    "gyro and accelerometer on different clocks and rates": ["motion/gyro-accel-different-clocks-and-rates",
                                                             "motion/streams-do-not-overlap"],
    "exposure outside the log": ["motion/exposure-outside-log", "motion/exposure-reversed"],
    "drift from integrating acceleration twice": ["motion/accel-bias-drift-0.1s", "motion/accel-bias-drift-1s",
                                                  "motion/accel-bias-drift-5s", "motion/accel-bias-drift-zero-mean-velocity",
                                                  "motion/accel-noise-drift-growth"],
    "homographies sending a point behind the camera": ["motion/homographies-behind-camera-displacements",
                                                       "motion/homographies-behind-camera-projective-blur",
                                                       "motion/translation-through-scene-plane"],
    "no motion (delta PSF)": ["psf/no-motion-delta-field", "psf/no-motion-blur-returns-input"]
    + [f"deconv/{m}/no-motion-returns-input" for m in report.METHODS]
    + [f"deconv-psf/{m}/no-motion-returns-input" for m in report.SINGLE_PSF],
    "PSF larger than its region or the image": ["psf/larger-than-image", "psf/larger-than-its-region",
                                                "psf/psf_field-larger-than-image", "motion/kernel-too-large-for-memory"]
    + [f"deconv/{m}/psf-larger-than-image" for m in report.METHODS]
    + [f"deconv-psf/{m}/psf-larger-than-image" for m in report.SINGLE_PSF],
    "box blur": ["psf/box-blur"] + [f"deconv/{m}/box-blur" for m in report.METHODS]
    + [f"deconv-psf/{m}/box-blur" for m in report.SINGLE_PSF],
    "PSF not summing to 1": ["psf/not-summing-to-1", "psf/not-summing-to-1-normalised"],
    "negative or NaN entries": ["psf/negative-entries", "psf/nan-entries", "psf/all-zero", "psf/nan-weights-in-rasterize"]
    + [f"deconv-psf/{m}/{c}" for m in report.SINGLE_PSF for c in ("negative-psf", "nan-psf")],
    "even-sized kernels": ["psf/even-sized-kernel", "psf/even-sized-kernel-in-PSFField", "psf/even-kernel_size-in-rasterize"]
    + [f"deconv-psf/{m}/even-sized-psf" for m in report.SINGLE_PSF],
    "blurred image with no noise": [f"deconv/{m}/noise-free" for m in report.METHODS]
    + [f"deconv-psf/{m}/noise-free" for m in report.SINGLE_PSF]
    + ["deconv-psf/unsupervised_wiener/noise-free-circular", "deconv-psf/unsupervised_wiener/noise-free-vs-scikit-image"],
    "clipped highlights": ["image/clipped-highlights"] + [f"deconv/{m}/clipped-highlights" for m in report.METHODS]
    + [f"deconv-psf/{m}/clipped-highlights" for m in report.SINGLE_PSF],
    "all-black and all-white images": ["image/all-black", "image/all-white", "image/all-white-uniform-field"]
    + [f"deconv{p}/{m}/all-{c}" for p, ms in (("", report.METHODS), ("-psf", report.SINGLE_PSF)) for m in ms
       for c in ("black", "white")],
    "1x1 and 1xN images": ["image/1x1", "image/1x1-grid-3x4", "image/1xN", "image/Nx1", "image/1x1-psf_field"]
    + [f"deconv{p}/{m}/{s}" for p, ms in (("", report.METHODS), ("-psf", report.SINGLE_PSF)) for m in ms
       for s in ("1x1", "1xN")],
    "uint8": ["image/uint8"] + [f"deconv{p}/{m}/uint8" for p, ms in (("", report.METHODS), ("-psf", report.SINGLE_PSF))
                                for m in ms],
    "float16": ["image/float16", "image/bfloat16"]
    + [f"deconv{p}/{m}/float16" for p, ms in (("", report.METHODS), ("-psf", report.SINGLE_PSF)) for m in ms],
    "float64": ["image/float64"],
    "non-contiguous and channels-last tensors": ["image/non-contiguous", "image/strided-slice", "image/channels-last"]
    + [f"deconv{p}/{m}/non-contiguous-and-channels-last" for p, ms in (("", report.METHODS), ("-psf", report.SINGLE_PSF))
       for m in ms],
    "batches mixing fields": ["image/batch-mixing-fields", "image/batch-field-size-mismatch"]
    + [f"deconv/{m}/batch-mixing-fields" for m in report.METHODS],
}


def test_every_item_of_design_section_9_has_cases():
    names = {c.name for c in CASES}
    missing = {item: [n for n in cases if n not in names] for item, cases in SECTION_9.items()}
    assert not {k: v for k, v in missing.items() if v}
    assert len(names) == len(CASES), "case names must be unique"


def test_every_case_states_its_expectation():
    for c in CASES:
        if c.raises is None:
            assert c.reference and c.bound is not None, f"{c.name}: a finite case needs a reference and a bound"
        else:
            assert issubclass(c.raises, TorchDeblurError) and c.match, f"{c.name}: an error case needs a library error and a match"


def test_the_report_judges_and_tabulates_cases(tmp_path):
    by_name = {c.name: c for c in CASES}
    ok_error = report.execute(by_name["motion/gap-in-exposure"])
    ok_finite = report.execute(by_name["motion/rate-10rad/s-pan"])
    assert (ok_error.status, ok_finite.status) == ("ok", "ok")
    assert ok_error.outcome.startswith("ExposureError: `exposure` [0.4, 0.7] s crosses a gap")
    assert ok_finite.outcome.startswith("finite") and ok_finite.dtype_diff is not None
    # a wrong expectation is reported as a failure, not raised
    wrong = report.Case(name="motion/wrong", run=by_name["motion/gap-in-exposure"].run, reference="x", bound=1.0)
    assert report.execute(wrong).status == "FAIL"
    warned = report.Case(name="psf/wrong", run=by_name["psf/not-summing-to-1"].run, reference="x", bound=1.0)
    bad = report.execute(warned)
    assert bad.status == "FAIL" and "unexpected warning" in bad.outcome
    text = report.table([ok_error, ok_finite])
    assert text.count("\n") == 3 and "| motion/gap-in-exposure | ExposureError" in text
    out = tmp_path / "stability.md"
    assert report.main(["--out", str(out), "-k", "motion/exposure-"]) == 0
    written = out.read_text()
    assert "| motion/exposure-zero-length | finite" in written and "| ok |" in written


def test_unexpected_library_warnings_are_errors_in_this_suite():
    # the pyproject filter the cases rely on to catch an unexpected warning
    import warnings

    with pytest.raises(TorchDeblurWarning):
        warnings.warn("x", TorchDeblurWarning)
