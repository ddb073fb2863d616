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
    cache.write_text(json.dumps({key: [1e-3, 2e-3], "another machine": [5.0, 6.0]}))
    assert speeds() == (1e-3, 2e-3)  # read, not measured (a measurement is about 1e-8)
    fresh = speeds(refresh=True)
    assert fresh != (1e-3, 2e-3) and fresh[0] < 1e-5
    entries = json.loads(cache.read_text())
    assert tuple(entries[key]) == fresh and entries["another machine"] == [5.0, 6.0]  # other entries kept


@pytest.mark.parametrize("content", ["not json {", "[1, 2]", '{"KEY": "fast"}', '{"KEY": [1e-8]}', '{"KEY": [-1.0, 1.0]}'])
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


def test_the_key_names_the_allocator_mode(monkeypatch):
    dev = torch.device("cpu")
    monkeypatch.setattr(allocator, "_kept", False)
    returned = cost._machine_key(dev)
    monkeypatch.setattr(allocator, "_kept", True)
    kept = cost._machine_key(dev)
    assert returned != kept and "freed memory kept" in kept and "freed memory returned" in returned
    assert f"{torch.get_num_threads()} threads" in kept and torch.__version__ in kept
