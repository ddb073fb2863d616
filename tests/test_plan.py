import numpy as np
import pytest

from torchdeblur.camera import Camera
from torchdeblur.errors import ExposureError, InputValueError
from torchdeblur.imu import STANDARD_GRAVITY, ImuLog
from torchdeblur.plan import make_plan

T = np.linspace(0.0, 1.0, 101)
EXPOSURE = (0.3, 0.4)


def log(omega, accel=None, gravity=True):
    n = len(T)
    g = np.tile([0.0, 0.0, -1.0], (n, 1)) if accel is not None and gravity else None
    a = None if accel is None else np.tile(accel, (n, 1)) + STANDARD_GRAVITY * np.tile([0.0, 0.0, -1.0], (n, 1))
    return ImuLog(time=T, gyro=np.tile(np.asarray(omega, float), (n, 1)), accel=a, gravity=g)


def camera(focal_length_mm=5.1, **kw):
    return Camera(focal_length_mm=focal_length_mm, pixel_size_mm=0.0017 * 4, image_size=(189, 253), **kw)


def decision(plan, name):
    return next(d for d in plan.decisions if d.name == name)


def test_far_scene_drops_translation_near_scene_keeps_it():
    moving = log([0.0, 0.05, 0.0], accel=[0.5, 0.0, 0.0])  # 0.5 m/s^2 sideways
    far = make_plan(moving, camera(), EXPOSURE, distance=100.0)
    near = make_plan(moving, camera(), EXPOSURE, distance=0.3)
    # f = 750 px, c = 0.5 * 0.5 * 0.1^2 = 2.5 mm: 750 * 0.0025 / d px
    assert not far.translation and far.distance is None
    assert decision(far, "translation").error_px == pytest.approx(750 * 0.0025 / 100.0, rel=0.05)
    assert near.translation and near.distance == 0.3
    assert "6.2" in decision(near, "translation").reason  # 750 * 0.0025 / 0.3 = 6.25 px
    unknown = make_plan(moving, camera(), EXPOSURE, distance=None)
    assert not unknown.translation and "far scene" in decision(unknown, "translation").reason


def test_pure_pan_of_a_narrow_view_needs_one_psf_and_a_roll_needs_a_grid():
    tele = camera(focal_length_mm=30.0)  # f = 4400 px over 253 columns: a narrow view
    pan = make_plan(log([0.0, 0.1, 0.0]), tele, EXPOSURE)
    assert pan.grid == (1, 1) and decision(pan, "grid").error_px <= 0.5
    roll = make_plan(log([0.0, 0.0, 0.5]), tele, EXPOSURE)
    assert roll.grid[0] * roll.grid[1] > 1
    assert decision(roll, "grid").error_px <= 0.5


def test_a_still_camera_skips_deconvolution():
    still = make_plan(log([0.0, 0.0, 0.0]), camera(), EXPOSURE)
    assert not still.deconvolve and still.blur_px < 1e-9 and still.grid == (1, 1)
    assert "returned" in decision(still, "deconvolve").saved


def test_rolling_shutter_and_gravity_are_used_only_where_present():
    moving = log([0.0, 0.05, 0.0], accel=[0.5, 0.0, 0.0], gravity=False)
    plan = make_plan(moving, camera(readout_time=0.02), EXPOSURE, distance=0.3)
    assert plan.rolling_shutter and plan.gravity == "estimated"
    plan = make_plan(log([0.0, 0.05, 0.0]), camera(), EXPOSURE)
    assert not plan.rolling_shutter and plan.gravity == "unused"
    text = str(plan)
    assert "translation" in text and "grid" in text and "deconvolve" in text
    assert plan.to_dict()["grid"] == list(plan.grid)


def test_plan_refuses_bad_input():
    with pytest.raises(ExposureError):
        make_plan(log([0.0, 0.1, 0.0]), camera(), (0.9, 1.5))
    with pytest.raises(InputValueError, match="exposure"):
        make_plan(log([0.0, 0.1, 0.0]), camera(), (0.4, 0.3))
    with pytest.raises(InputValueError, match="field_tolerance"):
        make_plan(log([0.0, 0.1, 0.0]), camera(), EXPOSURE, field_tolerance=0.0)


def test_budget_keeps_the_most_accurate_grid_that_fits_and_says_what_it_gave_up():
    roll = log([0.0, 0.0, 0.5])
    tele = camera(focal_length_mm=30.0)
    free = make_plan(roll, tele, EXPOSURE)
    assert free.grid != (1, 1) and free.cost is not None and "estimated" in decision(free, "budget").reason
    tight = make_plan(roll, tele, EXPOSURE, time_budget=free.cost.seconds * 0.5)
    assert tight.cost.seconds <= free.cost.seconds * 0.5
    assert "over the budget" in decision(tight, "grid").reason
    # the hyper-Laplacian's per-region solver (the cheaper) or a coarser grid was chosen
    assert tight.method_options.get("solver") == "regions" or tight.grid[0] * tight.grid[1] < free.grid[0] * free.grid[1]


def test_a_field_that_fits_no_budget_is_a_clear_error():
    from torchdeblur.errors import BudgetError

    with pytest.raises(BudgetError, match="memory budget.*GiB.*raise `memory_budget`"):
        make_plan(log([0.0, 0.0, 0.5]), camera(focal_length_mm=30.0), EXPOSURE, memory_budget=1000)
    # time is an estimate and a soft limit: the fastest candidate, said so
    hurried = make_plan(log([0.0, 0.0, 0.5]), camera(focal_length_mm=30.0), EXPOSURE, time_budget=1e-6)
    assert "no candidate fits the time budget" in decision(hurried, "grid").reason
    assert hurried.cost.seconds == min(
        make_plan(log([0.0, 0.0, 0.5]), camera(focal_length_mm=30.0), EXPOSURE, grids=[g], time_budget=1e-6).cost.seconds
        for g in [(1, 1), (2, 2), (3, 4), (6, 8), (12, 16), (24, 32)])


def test_the_cost_counts_the_saturation_masks_refreshes(monkeypatch):
    import torchdeblur.pipeline.cost as cost
    from torchdeblur.deconv.hyper_laplacian import MASK_REFRESHES

    # this machine's speeds measured quietly: the counts are under test, not a measurement under load
    monkeypatch.setattr(cost, "speeds", lambda device="cpu", refresh=False: (1.57e-8, 1.13e-9))
    deconvolution_cost = cost.deconvolution_cost

    opts = {"solver": "regions"}
    plain = deconvolution_cost("hyper_laplacian", opts, (512, 512), (2, 2), 10)
    masked = deconvolution_cost("hyper_laplacian", {**opts, "saturation": "auto"}, (512, 512), (2, 2), 10)
    assert f"{MASK_REFRESHES} mask refreshes" in masked.detail and "refreshes" not in plain.detail
    assert 0.75 * MASK_REFRESHES < masked.seconds / plain.seconds <= MASK_REFRESHES  # the shrinkage is not repeated
    off = deconvolution_cost("hyper_laplacian", {**opts, "saturation": "off"}, (512, 512), (2, 2), 10)
    assert off.seconds == plain.seconds
