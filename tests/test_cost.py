"""Tests of the plan's measured speeds: measured once, kept in the cache file, read back."""

import ast
import json
import subprocess
import sys

import pytest
import torch

from torchdeblur import allocator, cost
from torchdeblur.cost import CACHE_ENV, speeds, speeds_cache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache folder, and a process that has measured nothing yet."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(cost, "_SPEEDS", {})
    return tmp_path / "speeds.json"


def test_cache_file_is_where_the_environment_says(monkeypatch, tmp_path):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "here"))
    assert speeds_cache() == tmp_path / "here" / "speeds.json"
    monkeypatch.setenv(CACHE_ENV, "")
    assert speeds_cache() is None
    monkeypatch.delenv(CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert speeds_cache() == tmp_path / "xdg" / "torchdeblur" / "speeds.json"


def test_speeds_are_measured_once_and_read_back_by_a_fresh_process(cache):
    measured = speeds()
    assert cache.is_file() and all(v > 0 for v in measured)
    (key, kept), = json.loads(cache.read_text()).items()
    assert tuple(kept) == measured and key == cost._machine_key(torch.device("cpu"))
    # a fresh process reads the file instead of measuring: the same numbers to the last bit
    probe = "import torchdeblur.cost as c; print(repr(c.speeds()))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert ast.literal_eval(out.strip()) == measured


def test_kept_speeds_are_used_and_refresh_measures_again(cache):
    key = cost._machine_key(torch.device("cpu"))
    cache.write_text(json.dumps({key: [1e-3, 2e-3, 3e-3], "another machine": [5.0, 6.0, 7.0]}))
    assert speeds() == (1e-3, 2e-3, 3e-3)  # read, not measured (a measurement is about 1e-8)
    fresh = speeds(refresh=True)
    assert fresh != (1e-3, 2e-3, 3e-3) and fresh[0] < 1e-5 and 0 <= fresh[2] < 1e-6
    entries = json.loads(cache.read_text())
    assert tuple(entries[key]) == fresh and entries["another machine"] == [5.0, 6.0, 7.0]  # other entries kept


@pytest.mark.parametrize("content", ["not json {", "[1, 2]", '{"KEY": "fast"}', '{"KEY": [1e-8, 1e-9]}',
                                     '{"KEY": [-1.0, 1.0, 0.0]}', '{"KEY": [1.0, 1.0, -1.0]}'])
def test_an_unreadable_or_foreign_cache_is_measured_over(cache, content):
    cache.write_text(content.replace("KEY", cost._machine_key(torch.device("cpu"))))
    measured = speeds()
    assert all(0 < v < 1e-5 for v in measured)
    assert tuple(json.loads(cache.read_text())[cost._machine_key(torch.device("cpu"))]) == measured


def test_an_unwritable_or_disabled_cache_keeps_the_speeds_in_the_process(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(CACHE_ENV, str(blocker / "below"))  # a folder that cannot be made
    monkeypatch.setattr(cost, "_SPEEDS", {})
    measured = speeds()
    assert speeds() == measured and not (blocker / "below").exists()
    monkeypatch.setenv(CACHE_ENV, "")
    monkeypatch.setattr(cost, "_SPEEDS", {})
    speeds()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_the_speeds_do_not_depend_on_the_allocator_mode(cache, monkeypatch):
    """Issue 32: the command keeps its freed memory, Python returns it; with the mode in the key they
    measured their own speeds and planned the same photo differently. A process that keeps its memory
    now measures in a fresh child that returns it, under the one key."""
    dev = torch.device("cpu")
    monkeypatch.setattr(allocator, "_kept", False)
    returned = cost._machine_key(dev)
    monkeypatch.setattr(allocator, "_kept", True)
    assert cost._machine_key(dev) == returned and "freed memory" not in returned
    assert f"{torch.get_num_threads()} threads" in returned and torch.__version__ in returned

    def in_this_process(dev):
        raise AssertionError("measured in a process that keeps its freed memory")

    monkeypatch.setattr(cost, "_measure", in_this_process)
    measured = speeds()  # the child's measurement: its own import of the module, not the patched function
    assert all(0 < v < 1e-5 for v in measured[:2]) and measured[2] >= 0
    assert tuple(json.loads(cache.read_text())[returned]) == measured


def test_richardson_lucy_is_costed_for_its_support_and_its_levels(monkeypatch):
    """Issue 32: the plan estimated Richardson-Lucy 3-6 times too long on long blur (the kernels' full
    box where a streak reaches one way), and did not know the multiscale start."""
    monkeypatch.setattr(cost, "speeds", lambda device="cpu", refresh=False: (1.6e-8, 1.5e-9, 8e-10))
    size, grid, radius = (1080, 1920), (12, 16), 155
    box = cost.deconvolution_cost("richardson_lucy", {"weight": 1e-3}, size, grid, radius)
    streak = cost.deconvolution_cost("richardson_lucy", {"weight": 1e-3}, size, grid, radius, margins=(155, 0, 137, 0))
    assert streak.seconds < 0.6 * box.seconds and streak.bytes < box.bytes

    def seconds(**options):
        return cost.deconvolution_cost("richardson_lucy", {"weight": 1e-3, **options}, size, grid, radius,
                                       margins=(155, 0, 137, 0)).seconds

    per_iteration = (seconds(num_iter=30) - seconds(num_iter=0)) / 30
    coarse = seconds(num_iter=0, levels=2) - seconds(num_iter=0)  # 30 iterations at a quarter, 15 at a half
    assert 3 * per_iteration < coarse < 12 * per_iteration  # the prototype measured 7.3 iterations' worth
    assert seconds(levels="auto", num_iter="auto") == pytest.approx(seconds(levels=2, num_iter=20))  # 156 px: 2 levels
    assert seconds(levels="auto", num_iter="auto") < seconds(num_iter=30)
    detail = cost.deconvolution_cost("richardson_lucy", {"levels": "auto", "num_iter": "auto"}, size, grid, radius,
                                     margins=(155, 0, 137, 0)).detail
    assert "20 iterations after 2 coarse levels (30, 15 it.)" in detail
    # the damped total-variation step (the tensors' default weight's) holds and passes over one more array
    damped = cost.deconvolution_cost("richardson_lucy", {"weight": 1e-3, "tv_damping": 0.8}, size, grid, radius,
                                     margins=(155, 0, 137, 0))
    assert damped.seconds > streak.seconds and damped.bytes > streak.bytes
    # the extrapolated step costs its passes and arrays: at full resolution with `accelerate`, and at
    # every coarse level where they are extrapolated
    accelerated = cost.deconvolution_cost("richardson_lucy", {"weight": 1e-3, "accelerate": True}, size, grid, radius,
                                          margins=(155, 0, 137, 0))
    assert accelerated.seconds > damped.seconds and accelerated.bytes > damped.bytes
    monkeypatch.setattr(cost, "COARSE_ACCELERATE", True)
    assert seconds(num_iter=0, levels=2) - seconds(num_iter=0) > coarse


def test_fresh_memory_is_counted_only_for_arrays_above_the_threshold(monkeypatch):
    monkeypatch.setattr(cost, "speeds", lambda device="cpu", refresh=False: (1.6e-8, 1.5e-9, 0.0))
    quiet = [cost.deconvolution_cost("richardson_lucy", {"weight": 1e-3}, s, (3, 4), 30).seconds
             for s in ((1080, 1920), (3024, 4032))]
    monkeypatch.setattr(cost, "speeds", lambda device="cpu", refresh=False: (1.6e-8, 1.5e-9, 1e-9))
    faulted = [cost.deconvolution_cost("richardson_lucy", {"weight": 1e-3}, s, (3, 4), 30).seconds
               for s in ((1080, 1920), (3024, 4032))]
    assert faulted[0] == quiet[0]  # 1080p RGB arrays (25 MB) are reused from the heap
    assert faulted[1] > quiet[1] * 1.05  # 12 MP ones (146 MB) come fresh every time
