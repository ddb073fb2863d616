import json

import pytest

from torchdeblur.bench import QUICK, bench, format_table, parse_method
from torchdeblur.cli import main
from torchdeblur.errors import InputValueError

pytestmark = pytest.mark.usefixtures("one_thread")


def test_parse_method_casts_values():
    assert parse_method("richardson_lucy:num_iter=10,weight=2e-3,accelerate=true,border=masked") == (
        "richardson_lucy", {"num_iter": 10, "weight": 2e-3, "accelerate": True, "border": "masked"})
    assert parse_method("wiener") == ("wiener", {})
    with pytest.raises(InputValueError, match="key=value"):
        parse_method("wiener:weight")


def test_quick_bench_times_and_scores_every_stage():
    report = bench(**QUICK, restore=False)
    names = [s["name"] for s in report["stages"]]
    assert names[0].startswith("FFT floor") and names[-1] == "deblur wiener"
    assert report["size"] == [96, 128] and report["grid"] == [2, 2]
    (wiener,) = [s for s in report["stages"] if s["name"] == "deblur wiener"]
    assert wiener["psnr"] > report["input_psnr"] + 3  # the blur is large enough to restore
    assert all(s["psnr"] is None for s in report["stages"][:-1])
    assert "PSNR" in format_table(report).splitlines()[-1]


def test_cli_bench_quick(capsys):
    assert main(["bench", "--quick", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["scene"] == "quick" and report["size"] == [96, 128]
    (restore,) = [s for s in report["stages"] if s["name"].startswith("restore")]
    assert restore["psnr"] > report["input_psnr"] and "plan grid" in restore["note"]
