import subprocess
import sys
import textwrap

import pytest

PROBE = textwrap.dedent("""
    import sys, torch
    from torchdeblur.allocator import reuse_freed_memory

    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096

    applied = reuse_freed_memory() if sys.argv[1] == "reuse" else None
    x = torch.ones(200 * 2**20 // 4)  # 200 MB, above glibc's own mmap threshold
    held = rss()
    del x
    print(applied, (held - rss()) / 2**20)
""")


def freed_mib(mode: str):
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True).stdout.split()
    return out[0], float(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_freed_arrays_stay_in_the_process_for_reuse():
    # by default a freed 200 MB array goes back to the system; after reuse_freed_memory it stays
    assert freed_mib("default")[1] > 150
    applied, given_back = freed_mib("reuse")
    assert applied == "True" and given_back < 10


def test_the_command_keeps_freed_memory():
    from importlib.metadata import entry_points

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "torchdeblur"]
    assert script.value == "torchdeblur.cli:entry"


@pytest.mark.parametrize("command,reused", [(["bench", "--quick"], False), (["demo"], True)])
def test_the_command_reuses_freed_memory_except_to_bench(monkeypatch, command, reused):
    # bench's peak-memory column needs each stage's memory given back
    from torchdeblur import cli

    calls = []
    monkeypatch.setattr(cli, "reuse_freed_memory", lambda: calls.append(True))
    monkeypatch.setattr(cli, f"cmd_{command[0]}", lambda args: 0)
    assert cli.main(command, reuse_memory=True) == 0
    assert calls == ([True] if reused else [])
    assert cli.main(command) == 0 and len(calls) == reused  # main alone, as tests call it: never


def test_the_process_knows_whether_it_keeps_freed_memory():
    # the plan's cached speeds are keyed by it (torchdeblur.cost.speeds)
    probe = ("import torchdeblur as td; from torchdeblur.allocator import freed_memory_kept; "
             "before = freed_memory_kept(); applied = td.reuse_freed_memory(); print(before, applied, freed_memory_kept())")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "False" and out[2] == out[1]
