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


def test_budget_keeps_the_coarsest_grid_within_tolerance_that_fits_and_says_what_it_gave_up():
    roll = log([0.0, 0.0, 0.5])
    tele = camera(focal_length_mm=30.0)
    free = make_plan(roll, tele, EXPOSURE)
    assert free.grid != (1, 1) and free.cost is not None and "estimated" in decision(free, "budget").reason
    # the hyper-Laplacian's per-region solver fits a budget its operator does not, on the same grid
    regions = make_plan(roll, tele, EXPOSURE, method_options={"solver": "regions"})
    if regions.cost.seconds < free.cost.seconds:
        tight = make_plan(roll, tele, EXPOSURE, time_budget=regions.cost.seconds * 1.01)
        assert tight.grid == free.grid and tight.method_options.get("solver") == "regions"
        assert "over the budget" in decision(tight, "grid").reason


def _fake_costs(monkeypatch, seconds, bytes_=None):
    """The plan's cost of a grid: ``seconds[grid]`` s and ``bytes_[grid]`` bytes (1 kB where not given)."""
    import torchdeblur.pipeline.plan as plan_module
    from torchdeblur.cost import Cost

    def fake(method, options, image_size, grid, radius, **kwargs):
        return Cost(seconds[tuple(grid)], (bytes_ or {}).get(tuple(grid), 1000), "fake")

    monkeypatch.setattr(plan_module, "deconvolution_cost", fake)
    return plan_module._within_budget


MEASURED = [((1, 1), 8.0, 30.0), ((2, 2), 4.0, 15.0), ((3, 4), 2.0, 9.0), ((6, 8), 0.2, 1.0)]
"""(grid, RMS px, worst px) coarsest first; 6 x 8 within the 0.25 px tolerance; a 100 px blur: 10 px allowed."""
SECONDS = {(1, 1): 1.0, (2, 2): 2.0, (3, 4): 4.0, (6, 8): 8.0}


@pytest.mark.parametrize("budget, memory, grid, words", [
    (10.0, 1e9, (6, 8), None),  # the grid within tolerance fits
    (5.0, 1e9, (3, 4), "the budget costs 9 px of path error at worst (2 px RMS) against 6x8"),
    (3.0, 1e9, (3, 4), "time budget grown from 3 s to est. 4 s to keep the paths within 10 px at worst (9 px): the "
                       "most accurate grid within it, 2x2, is 15 px off at worst"),
    (0.5, 1e9, (3, 4), "time budget grown from 0.5 s to est. 4 s"),  # nothing fits the time: grown too
])
def test_accuracy_comes_before_the_time_budget(monkeypatch, budget, memory, grid, words):
    """Issue 32: a grid whose worst path error is a sizeable fraction of the blur is not a faster
    answer: the plan says what the budget costs in path error, and grows the budget rather than
    return a wrong field."""
    choose = _fake_costs(monkeypatch, SECONDS)
    got = choose(MEASURED, 0.25, "richardson_lucy", {}, (100, 100), 4, 1, 3, budget, int(memory), "cpu", None, 10.0)
    assert got[0] == grid
    if words is None:
        assert got[5] is None
    else:
        assert words in got[5]


def test_memory_is_never_grown(monkeypatch):
    from torchdeblur.errors import BudgetError

    choose = _fake_costs(monkeypatch, SECONDS, {(1, 1): 1000, (2, 2): 2000, (3, 4): 4 * 10**6, (6, 8): 8 * 10**6})
    # 3 x 4 and 6 x 8 exceed the memory: the most accurate within it, said so, however long the time budget
    got = choose(MEASURED, 0.25, "richardson_lucy", {}, (100, 100), 4, 1, 3, 100.0, 10**5, "cpu", None, 10.0)
    assert got[0] == (2, 2) and "no grid within the memory budget keeps the paths within 10 px" in got[5]
    with pytest.raises(BudgetError, match="memory budget"):
        choose(MEASURED, 0.25, "richardson_lucy", {}, (100, 100), 4, 1, 3, 100.0, 500, "cpu", None, 10.0)


def test_the_plan_grows_the_time_budget_on_a_long_roll_and_says_so():
    roll = log([0.0, 0.0, 2.0])  # about 31 px of blur at the corners
    tele = camera(focal_length_mm=30.0)
    one = make_plan(roll, tele, EXPOSURE, method="richardson_lucy", grids=[(1, 1)])
    tight = make_plan(roll, tele, EXPOSURE, method="richardson_lucy", time_budget=one.cost.seconds * 1.01)
    reason = decision(tight, "grid").reason
    assert "time budget grown" in reason and "the most accurate grid within it, 1x1, is" in reason
    assert tight.cost.seconds > one.cost.seconds * 1.01 and tight.grid[0] * tight.grid[1] > 1
    from torchdeblur.pipeline.plan import accuracy_limit

    worst = float(reason.split("at worst (")[1].split(" px")[0])
    assert worst <= accuracy_limit(tight.blur_px, 0.25)


def test_support_margins_follow_the_paths():
    import torch
    from torchdeblur.pipeline.plan import support_margins

    paths = torch.tensor([[[0.0, 0.0], [3.2, -1.5], [7.9, -4.0]]], dtype=torch.float64)  # right and up
    assert support_margins(paths) == (0, 4, 8, 0)  # (top, bottom, left, right): reads 8 px left, 4 below


def test_a_field_that_fits_no_budget_is_a_clear_error():
    from torchdeblur.errors import BudgetError

    with pytest.raises(BudgetError, match="memory budget.*GiB.*raise `memory_budget`"):
        make_plan(log([0.0, 0.0, 0.5]), camera(focal_length_mm=30.0), EXPOSURE, memory_budget=1000)
    # time is an estimate and a soft limit: the fastest candidate within the accuracy, said so
    hurried = make_plan(log([0.0, 0.0, 0.5]), camera(focal_length_mm=30.0), EXPOSURE, time_budget=1e-6)
    assert "no candidate fits it" in decision(hurried, "grid").reason


def test_the_cost_counts_the_saturation_masks_refreshes(monkeypatch):
    import torchdeblur.pipeline.cost as cost
    from torchdeblur.deconv.hyper_laplacian import MASK_REFRESHES

    # this machine's speeds measured quietly: the counts are under test, not a measurement under load
    monkeypatch.setattr(cost, "speeds", lambda device="cpu", refresh=False: (1.57e-8, 1.13e-9, 1e-9))
    deconvolution_cost = cost.deconvolution_cost

    opts = {"solver": "regions"}
    plain = deconvolution_cost("hyper_laplacian", opts, (512, 512), (2, 2), 10)
    masked = deconvolution_cost("hyper_laplacian", {**opts, "saturation": "auto"}, (512, 512), (2, 2), 10)
    assert f"{MASK_REFRESHES} mask refreshes" in masked.detail and "refreshes" not in plain.detail
    assert 0.75 * MASK_REFRESHES < masked.seconds / plain.seconds <= MASK_REFRESHES  # the shrinkage is not repeated
    off = deconvolution_cost("hyper_laplacian", {**opts, "saturation": "off"}, (512, 512), (2, 2), 10)
    assert off.seconds == plain.seconds


def test_the_photo_method_takes_a_cheaper_schedule_before_a_wrong_grid(monkeypatch):
    """Richardson-Lucy's own schedule (``levels``/``num_iter`` "auto") first; where it fits on no grid
    accurate enough, its cheaper multiscale schedules (RL_SCHEDULES), before the budget is grown."""
    import torchdeblur.pipeline.plan as plan_module
    from torchdeblur.cost import Cost

    def fake(method, options, image_size, grid, radius, **kwargs):
        n = 30 if options.get("num_iter") == "auto" else options["num_iter"]
        return Cost(SECONDS[tuple(grid)] * n / 30, 1000, "fake")

    monkeypatch.setattr(plan_module, "deconvolution_cost", fake)
    auto = {"levels": "auto", "num_iter": "auto", "weight": 1e-3}
    margins = (100, 0, 90, 0)  # 101 x 91 px of support: one coarse level of its own
    choose = plan_module._within_budget
    got = choose(MEASURED, 0.25, "richardson_lucy", auto, (100, 100), 100, 1, 3, 2.0, 10**9, "cpu", margins, 10.0)
    assert got[0] == (3, 4) and got[3]["num_iter"] == 10 and got[3]["levels"] == 1
    assert "cheaper schedule with 10 iterations after 1 coarse level" in got[5]
    # the caller's own schedule is never changed
    fixed = {"levels": 1, "num_iter": 20, "weight": 1e-3}
    got = choose(MEASURED, 0.25, "richardson_lucy", fixed, (100, 100), 100, 1, 3, 2.0, 10**9, "cpu", margins, 10.0)
    assert got[3] == fixed and "time budget grown" in got[5]
