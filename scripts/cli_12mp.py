"""A 12 MP photo through the command line: the default restore against the FFT floor, and its peak memory (issue 32).

The photo: scikit-image's astronaut resized to 3024 x 4032 and taken as sRGB, linearised, six
lamps at 2-20 x white painted in, blurred in linear light by the motion of :func:`torchdeblur.bench`'s
"global" scene (the iPhone 13 wide camera, 0.1 s of synthetic hand shake) through the library's
forward model of a dense 24 x 32 field (bench's own 3 x 4 field is up to 9 px off the motion's
paths, so a restore on the plan's finer field would be scored against a different blur),
Poisson-Gaussian noise (ISO 200: 2000 e- at white, read noise 0.0015), clipped at white (the
lamps' discs and their blur saturate), sRGB, 8 bit, JPEG quality 90, written to a file with the
hand-shake log as the command line's CSV. The astronaut is a 512 x 512 picture enlarged about
6 times: it has next to no detail at full resolution, so its PSNR cannot judge how many
full-resolution iterations a 12 MP photo needs. ``--long``: also the 12 MP photo of
``scripts/_long_blur.py`` (real shake, 30 ms rolling shutter, about 300 px of blur).

Then, as a user would, in fresh processes one after the other: ``torchdeblur bench --size 3024
4032 --methods wiener --no-restore`` (the FFT floor, the median of 5, in a process that returns
its freed memory as ``bench`` does), ``torchdeblur deblur PHOTO --imu LOG --exposure ...
--camera iphone13-wide -o OUT`` (the default pipeline: a photo from a file, so linear light, the
saturation mask and the photo method) ``--runs`` times, under ``/usr/bin/time -v`` for the peak
resident memory, and the bench again. The floor is the mean of the two benches: on the shared 2
cores one bench's floor moved between 0.62 and 1.05 s in three consecutive runs of this script,
more than the restore did (20.6-24.9 s), so a ratio of single readings followed the floor. The
restore's time is the median over the runs of what the command reports for its plan, PSF field
and deconvolution; the whole command's wall time (imports, JPEG decoding and encoding) is shown
beside it.

Writes ``scripts/results/cli_12mp.md``.

    flock /tmp/torchdeblur-bench.lock python scripts/cli_12mp.py [--long]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.bench import SCENES, scene_inputs  # noqa: E402
from torchdeblur.color import linear_to_srgb, srgb_to_linear  # noqa: E402
from torchdeblur.metrics import psnr  # noqa: E402
from torchdeblur.noise import poisson_gaussian_noise  # noqa: E402

import _long_blur as lb  # noqa: E402
from _scenes import write_results  # noqa: E402

SIZE = (3024, 4032)
LAMPS = [((540, 800), 14, 2.0), ((400, 2600), 11, 4.0), ((1600, 1700), 18, 8.0), ((2500, 900), 20, 12.0),
         ((2200, 3200), 14, 16.0), ((1100, 3600), 11, 20.0)]
"""``((row, col), radius px, brightness x white)``."""

RENDER_GRID = (24, 32)
"""The field the hand-shake photo is rendered with: denser than any grid the plan picks for it."""


def executable() -> str:
    """The ``torchdeblur`` command beside this Python."""
    here = Path(sys.executable).with_name("torchdeblur")
    return str(here) if here.exists() else (shutil.which("torchdeblur") or "torchdeblur")


def global_photo(folder: Path):
    """The hand-shake 12 MP photo and its log: ``(photo path, log path, exposure, sharp (1, 3, H, W) sRGB)``."""
    cam, log, _, image, _ = scene_inputs(SIZE, "global")
    field = td.psf_field(log, cam, SCENES["global"]["exposure"], grid=RENDER_GRID)
    lin = srgb_to_linear(image.double())
    rows, cols = torch.meshgrid(torch.arange(SIZE[0]), torch.arange(SIZE[1]), indexing="ij")
    for (r, c), rad, level in LAMPS:
        lin[..., (rows - r) ** 2 + (cols - c) ** 2 <= rad**2] = level
    with torch.no_grad():
        blurred = td.spatially_variant_blur(lin.float(), field).double()
    noisy = poisson_gaussian_noise(blurred.clamp_min(0), 2000.0, 0.0015, generator=0).clamp(0, 1)
    path = folder / "photo_12mp.jpg"
    _write_jpeg(linear_to_srgb(noisy), path)
    return path, log.to_csv(folder / "log_12mp.csv"), SCENES["global"]["exposure"], linear_to_srgb(lin.clamp(0, 1)).float(), "iphone13-wide"


def long_photo(folder: Path):
    """The 12 MP photo of ``_long_blur.py`` and its log, with a camera profile of its own."""
    spec = lb.SCENES["12mp-long"]
    _, sharp, log, cam = lb.scene(spec)
    photons, read = lb.ISO[spec.iso]
    noisy = poisson_gaussian_noise(lb.blurred_linear(spec).double().clamp_min(0), photons, read, generator=0).clamp(0, 1)
    path = folder / "photo_12mp_long.jpg"
    _write_jpeg(linear_to_srgb(noisy), path)
    log_path = log.to_csv(folder / "log_12mp_long.csv")
    profile = folder / "long_camera.yaml"
    profile.write_text(f"focal_length_mm: {cam.focal_length_mm}\npixel_size_mm: 0.0017\nreadout_time: {cam.readout_time}\n")
    return path, log_path, lb.EXPOSURE, sharp, str(profile)


def _write_jpeg(photo: torch.Tensor, path: Path) -> None:
    """``(1, 3, H, W)`` sRGB values in [0, 1] written as an 8-bit JPEG of quality 90 (Pillow, 4:2:0)."""
    import numpy as np
    from PIL import Image

    arr = (photo[0].permute(1, 2, 0).clamp(0, 1).numpy() * 255).round().astype(np.uint8)
    Image.fromarray(arr).save(path, format="JPEG", quality=90)


def run(cmd, env) -> tuple:
    """``(stdout, wall seconds, peak resident MiB)`` of ``cmd`` under ``/usr/bin/time -v``."""
    t0 = time.perf_counter()
    out = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{cmd} failed: {out.stderr[-2000:]}")
    peak = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", out.stderr).group(1)) / 1024
    return out.stdout, wall, peak


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--long", action="store_true", help="also the long-blur 12 MP photo")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "cli_12mp.md"))
    ap.add_argument("--threads", type=int, default=None, help="OMP_NUM_THREADS for both commands (default: torch's own)")
    ap.add_argument("--runs", type=int, default=3, help="restores of each photo (the median is reported)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    load0 = os.getloadavg()[0]
    env = dict(os.environ)
    if args.threads is not None:
        env["OMP_NUM_THREADS"] = str(args.threads)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        photos = [("hand shake (bench 'global' motion, rendered on 24x32)", global_photo(folder))]
        if args.long:
            photos.append(("real shake, rolling shutter, about 300 px (12mp-long)", long_photo(folder)))

        def bench():
            out, _, _ = run([executable(), "bench", "--size", str(SIZE[0]), str(SIZE[1]), "--methods", "wiener",
                             "--no-restore", "--json", "--repeats", "5"], env)
            report = json.loads(out)
            print(f"FFT floor {report['stages'][0]['seconds']:.3f} s ({report['threads']} threads)", flush=True)
            return report

        report = bench()
        for label, (photo, log, exposure, sharp, camera) in photos:
            out_path = folder / (photo.stem + "_restored.jpg")
            runs = []
            for _ in range(args.runs):
                stdout, wall, peak = run([executable(), "deblur", str(photo), "--imu", str(log), "--exposure",
                                          str(exposure[0]), str(exposure[1]), "--camera", camera, "-o", str(out_path),
                                          "--force"], env)
                stages = dict((k, float(v)) for k, v in re.findall(r"(\w+) ([0-9.]+) s", stdout.strip().splitlines()[-1]))
                runs.append((sum(stages.values()), stages, wall, peak))
                print(f"{label}: restore {runs[-1][0]:.1f} s", flush=True)
            restore, stages, wall, _ = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
            peak = max(r[3] for r in runs)  # the largest of the runs, beside the median's time
            restored, _ = td.io.read_image(out_path)
            blurred, _ = td.io.read_image(photo)
            score = float(psnr(restored[None].clamp(0, 1), sharp, crop=64))
            base = float(psnr(blurred[None].clamp(0, 1), sharp, crop=64))
            plan = "\n".join(line for line in stdout.splitlines() if line.startswith("  ") or line.startswith("plan"))
            rows.append(dict(label=label, restore=restore, stages=stages, wall=wall, peak=peak, psnr=score, input=base,
                             plan=plan, load=os.getloadavg()[0], runs=[r[0] for r in runs]))
        after = bench()
    floors = (report["stages"][0]["seconds"], after["stages"][0]["seconds"])
    floor = sum(floors) / 2
    for r in rows:
        print(f"{r['label']}: restore {r['restore']:.1f} s = {r['restore'] / floor:.1f} x floor, command {r['wall']:.1f} s, "
              f"peak {r['peak']:.0f} MiB, {r['psnr']:.2f} dB (input {r['input']:.2f})", flush=True)
    lines = ["| photo | restore, median (plan + PSFs + deconvolution) | each run (s) | x FFT floor | target <= 25 x | "
             "whole command (s) | peak resident (GB, 10^9 B) | target <= 4 GB | PSNR (dB) | input (dB) | load |",
             "|---|---:|---|---:|---|---:|---:|---|---:|---:|---:|"]
    for r in rows:
        ratio = r["restore"] / floor
        gb = r["peak"] * 2**20 / 1e9  # MiB -> GB
        lines.append(f"| {r['label']} | {r['restore']:.1f} s ({', '.join(f'{k} {v:.1f}' for k, v in r['stages'].items())}) "
                     f"| {', '.join(f'{t:.1f}' for t in r['runs'])} | {ratio:.1f} | {'yes' if ratio <= 25 else '**no**'} | "
                     f"{r['wall']:.1f} | {gb:.2f} | {'yes' if gb <= 4 else '**no**'} | {r['psnr']:.2f} | {r['input']:.2f} | {r['load']:.1f} |")
    plans = "\n\n".join(f"**{r['label']}**:\n\n```\n{r['plan']}\n```" for r in rows)
    text = (f"# A 12 MP photo through the command line\n\n{' '.join(__doc__.split(chr(10) + chr(10))[1].split())}\n\n"
            f"{' '.join(__doc__.split(chr(10) + chr(10))[2].split())}\n\n"
            f"FFT floor {floor * 1e3:.0f} ms (`torchdeblur bench`, {report['threads']} threads, the mean of {floors[0] * 1e3:.0f} "
            f"ms before the restores and {floors[1] * 1e3:.0f} ms after); torch "
            f"{torch.__version__}; {os.cpu_count()} cores shared with other sessions' work (load {load0:.1f} at the "
            f"start); total {time.perf_counter() - t_start:.0f} s.\n\n" + "\n".join(lines) + "\n\nThe plans:\n\n" + plans + "\n")
    write_results(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
