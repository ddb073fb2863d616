"""What a burst's data allow: the linear oracle's gain of several frames over the reference alone (issue 30).

For the bursts of ``burst_study.py`` (the same seeds, logs, frame times and reference: the hand
shake with 3 and 5 frames around frame 3, the steady pan with 3 around frame 1), each frame's PSF
at the image centre (its own field of one cell: the viewpoint change between frames is a shift,
which leaves the spectrum's magnitude alone) and the scene's power spectrum ``S`` (the study's
mosaic in linear light, grey, a 1024 x 1536 centre crop, Hann-windowed, averaged over 5 x 5
frequencies) give, frequency by frequency, the mean squared error of the best linear estimate
of the scene from the frames, ``1 / (1 / S + sum_j |K_j|^2 / sigma^2)``, with the frames'
independent noise ``sigma^2`` the study's Poisson-Gaussian variance at the crop's mean level
(2000 photons at white, read noise 0.002). Three estimates of the reference frame's scene:

- **reference alone**: its own ``|K_k|^2``;
- **noise averaged**: the reference's blur as many times as the burst has frames (the gain of
  averaging the noise alone, what extra frames give where their blurs are all the same);
- **burst**: every frame's own blur (the blurs' different zeros as well).

An oracle (the truth's spectrum as the prior, one PSF per frame, circular, no JPEG, no
saturation, no registration error): what a solver whose prior knew the scene's spectrum could
gain from the extra frames, against which ``burst_study.py``'s measured gains (a total-variation
prior, the exact rolling-shutter fields) can be read. It is not a bound on a non-linear prior's
PSNR (the single frames' own values here are far above what the study restores), only on the
gain that the data hold for a prior of that strength.

Beside each row, the gain ``burst_study.py`` measured on the same burst (its committed results
file; the best of its solver variants, where it ran that seed).

Writes ``scripts/results/burst_bound.md``; a few seconds.

    python scripts/burst_bound.py
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torchdeblur as td  # noqa: E402
from torchdeblur.calibration.exif import blur_extent  # noqa: E402

import _real_bursts as rb  # noqa: E402
from burst_study import burst_of, solver_variant  # noqa: E402
from _scenes import write_results  # noqa: E402

CROP = (1024, 1536)
SMOOTH = 5
BURSTS = (("hand shake", "shake", 3, (2, 3, 4)), ("hand shake", "shake", 3, (1, 2, 3, 4, 5)),
          ("steady pan", "pan", 1, (0, 1, 2)))
"""``(name, motion, reference, frames)``: the bursts of ``burst_study.py``."""


def centre_crop(scene: torch.Tensor) -> torch.Tensor:
    """The ``CROP`` centre of ``scene`` ``(1, 3, H, W)``, ``(3, *CROP)``."""
    h, w = scene.shape[-2:]
    r0, c0 = (h - CROP[0]) // 2, (w - CROP[1]) // 2
    return scene[0, :, r0: r0 + CROP[0], c0: c0 + CROP[1]]


def scene_spectrum(scene: torch.Tensor) -> torch.Tensor:
    """``S``: the power spectrum per pixel of the grey :func:`centre_crop` of ``scene`` ``(1, 3, H, W)``, float64."""
    grey = centre_crop(scene).double().mean(0)
    win = torch.hann_window(CROP[0], dtype=torch.float64)[:, None] * torch.hann_window(CROP[1], dtype=torch.float64)
    power = torch.fft.fft2((grey - grey.mean()) * win).abs() ** 2 / win.pow(2).sum()
    return torch.nn.functional.avg_pool2d(power[None], SMOOTH, 1, SMOOTH // 2, count_include_pad=False)[0]


def transfer_power(log, cam, start: float) -> torch.Tensor:
    """``|K|^2`` on the ``CROP`` grid of the centre PSF of the frame exposed from ``start``, float64."""
    field = td.psf_field(log, cam, (start, start + rb.EXPOSURE), grid=(1, 1))
    k = field.kernels.reshape(-1, *field.kernels.shape[-2:])[0].double()
    if max(k.shape) > min(CROP):
        raise ValueError(f"a {tuple(k.shape)} PSF does not fit the {CROP} crop")
    pad = torch.zeros(CROP, dtype=torch.float64)
    pad[: k.shape[0], : k.shape[1]] = k / k.sum()
    return torch.fft.fft2(pad).abs() ** 2


def oracle_mse(power: torch.Tensor, transfers, sigma2: float) -> float:
    """The linear oracle's mean squared error per pixel from frames of transfer powers ``transfers``."""
    return float((1.0 / (1.0 / power.clamp_min(1e-30) + sum(transfers) / sigma2)).mean())


def measured_gains(path: Path) -> dict:
    """``{(burst name, frames): gain dB}`` from ``burst_study.py``'s results, the best of a burst's solver
    variants (rows named ``"<burst>: burst ..."``; its robustness rows are other data and left out)."""
    gains: dict = {}
    if not path.exists():
        return gains
    for line in path.read_text().splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) < 9 or not cells[2].isdigit() or not solver_variant(cells[1]):
            continue
        key = (burst_of(cells[1]), int(cells[2]))
        gains[key] = max(gains.get(key, -math.inf), float(cells[7].strip("*")))
    return gains


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "scripts" / "results" / "burst_bound.md")
    ap.add_argument("--study", type=Path, default=ROOT / "scripts" / "results" / "burst_study.md")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    start = time.perf_counter()
    logpath = args.data / "phone_shake_gyro" / "gyro_train.txt"
    scene = rb.mosaic((rb.SIZE[0] + 2 * rb.MARGIN, rb.SIZE[1] + 2 * rb.MARGIN))  # the study's scene
    power = scene_spectrum(scene)
    level = float(centre_crop(scene).mean())
    sigma2 = level / rb.PHOTONS + rb.READ_SIGMA ** 2
    cam = td.Camera(focal_length_px=rb.FOCAL_PX, image_size=rb.SIZE, readout_time=rb.READOUT)
    measured = measured_gains(args.study)
    text = "\n\n".join(__doc__.split("\n\n")[1:-2])
    lines = [
        "# What a burst's data allow: the linear oracle (`python scripts/burst_bound.py`)", "", text, "",
        f"Noise {math.sqrt(sigma2) * 255:.2f}/255 (linear, the crop's mean level {level:.3f}); "
        f"{time.strftime('%Y-%m-%d')}; measured gains from `{args.study.relative_to(ROOT)}`.", "",
        "| burst | frames | reference | blur px (per frame) | reference alone dB | noise averaged dB (gain) "
        "| burst dB (gain) | of the gain, from the blurs' differences | measured gain dB | measured / oracle gain |",
        "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for seed in args.seeds:
        shake, panned, t0, _, _ = rb.study_motion(logpath, seed)
        for name, motion, k, frames in BURSTS:
            log = shake if motion == "shake" else panned
            times = {j: t0 + j / rb.FPS for j in frames}
            transfers = {j: transfer_power(log, cam, times[j]) for j in frames}
            blur = [blur_extent(log, cam, (times[j], times[j] + rb.EXPOSURE)) for j in frames]
            alone = -10 * math.log10(oracle_mse(power, [transfers[k]], sigma2))
            same = -10 * math.log10(oracle_mse(power, [transfers[k]] * len(frames), sigma2))
            burst = -10 * math.log10(oracle_mse(power, list(transfers.values()), sigma2))
            share = (burst - same) / (burst - alone) if burst > alone else float("nan")
            got = measured.get((f"{name}, seed {seed}", len(frames)))
            seen = "not run | " if got is None else f"{got:+.2f} | {got / (burst - alone):.0%}"
            lines.append(f"| {name}, seed {seed} | {len(frames)} | {k} | {', '.join(f'{b:.0f}' for b in blur)} | "
                         f"{alone:.2f} | {same:.2f} ({same - alone:+.2f}) | {burst:.2f} ({burst - alone:+.2f}) | "
                         f"{share:.0%} | {seen} |")
            print(lines[-1], flush=True)
    lines += ["", f"Total {time.perf_counter() - start:.1f} s.", ""]
    write_results(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
