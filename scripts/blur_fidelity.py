"""Fidelity of the PSF-field forward model against the exact projective blur.

Scene: scikit-image's ``astronaut()`` resized to 768 x 1024 (H x W), RGB; 0.1 s of smooth
synthetic hand shake (a random angular-velocity curve, rotation only), ``f = 3000 px``,
principal point at the centre. The exact blurred image is ``projective_blur(image, H(t))``
with ``H(t) = K R(t)^T K^-1``; the approximation is ``spatially_variant_blur`` with one PSF per
cell (the path of the cell centre through ``H(t)``, rasterised bilinearly, equal time weights)
for grids from 1 x 1 to 12 x 16 and several window shapes, plus the seed's way (hard-edged
regions, each blurred with its own PSF and stitched).

Prints the tables and writes them (markdown) to ``scripts/results/blur_fidelity.md`` (``--out``).

    flock /tmp/torchdeblur-bench.lock python scripts/blur_fidelity.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchdeblur.blur import border_index, projective_blur, spatially_variant_blur  # noqa: E402
from torchdeblur.field import PSFField, cell_centres  # noqa: E402
from torchdeblur.psf import displacements, rasterize  # noqa: E402

from _scenes import field_from_homographies, photo, write_results  # noqa: E402


H_IMG, W_IMG = 768, 1024
FOCAL = 3000.0
EXPOSURE = 0.1
GRIDS = [(1, 1), (2, 2), (3, 4), (6, 8), (12, 16)]
WINDOW_SHAPES = [  # (label, window, overlap)
    ("hat, overlap 1", "hat", 1.0),
    ("cosine, overlap 1", "cosine", 1.0),
    ("hat, overlap 0.5", "hat", 0.5),
    ("cosine, overlap 0.5", "cosine", 0.5),
    ("box (overlap 0)", "hat", 0.0),
]


def hand_shake(seed: int, peaks, samples: int):
    """Smooth random angular velocity (rad/s) with the given peak |rate| per axis, integrated on SO(3).

    Returns times ``(S,)``, rates ``(S, 3)`` and ``R(t)`` ``(S, 3, 3)`` (camera at t in the t0 frame).
    The product of the steps is taken in time order; ``_scenes.rotation_homographies`` takes it by
    parallel prefix (the same rotations to round-off, not to the bit), so it is kept here.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, EXPOSURE, samples)
    fine = np.linspace(0.0, EXPOSURE, 4001)  # the peak is measured on a fixed fine grid
    rates = np.zeros((samples, 3))
    for axis, peak in enumerate(peaks):
        f = rng.uniform(2.0, 12.0, size=4)  # Hz: the hand-tremor band
        a = rng.normal(size=4)
        ph = rng.uniform(0, 2 * np.pi, size=4)
        off = rng.normal()

        def curve(tt):
            return (a[None] * np.sin(2 * np.pi * f[None] * tt[:, None] + ph[None])).sum(1) + off

        rates[:, axis] = curve(t) * peak / np.abs(curve(fine)).max()
    rot = [np.eye(3)]
    for i in range(samples - 1):  # dR/dt = R [w]x, midpoint rate, exponential map per step
        step = 0.5 * (rates[i] + rates[i + 1]) * (t[i + 1] - t[i])
        rot.append(rot[-1] @ Rotation.from_rotvec(step).as_matrix())
    return t, rates, np.stack(rot)


def intrinsics() -> np.ndarray:
    return np.array([[FOCAL, 0, (W_IMG - 1) / 2], [0, FOCAL, (H_IMG - 1) / 2], [0, 0, 1.0]])


def homographies(rot: np.ndarray) -> torch.Tensor:
    k = intrinsics()
    return torch.from_numpy(k @ np.transpose(rot, (0, 2, 1)) @ np.linalg.inv(k))  # t0 pixels -> t pixels


def field_for(hom: torch.Tensor, grid, k: int, jacobian: bool = False) -> PSFField:
    """PSF per cell: the cell centre's path, equal time weights (each kernel sums to 1).

    ``jacobian=True`` weights each path point by the area change of its homography at the
    centre, ``|det dH_s(p)/dp| = det(H_s) / w_s(p)^3``: the flux factor that turns the scatter
    form of the blur (``sum_p I(p) K_p(x - p)``) into the exact gather form
    ``mean_s I(H_s^-1 x)``. Those kernels sum to ``mean_s |det|`` (within about 1 % of 1).
    """
    if not jacobian:
        return field_from_homographies(hom, (H_IMG, W_IMG), grid, kernel_size=k)
    centres = cell_centres((H_IMG, W_IMG), grid).reshape(-1, 2)
    d = displacements(hom, centres)
    ph = torch.cat([centres, torch.ones_like(centres[:, :1])], -1)
    w = torch.einsum("sij,pj->psi", hom, ph)[..., 2]
    jac = torch.linalg.det(hom)[None] / w**3  # (P, S)
    kernels = rasterize(d, weights=jac, kernel_size=k) * jac.mean(1)[:, None, None]
    return PSFField(kernels=kernels.reshape(*grid, k, k), image_size=(H_IMG, W_IMG))


def seed_stitched(x: torch.Tensor, field: PSFField, border_type: str) -> torch.Tensor:
    """The seed's way: each hard-edged region of the output is the image blurred with that region's PSF."""
    gh, gw = field.grid
    k = field.kernel_size
    r = k // 2
    out = torch.zeros_like(x)
    for i in range(gh):
        v0, v1 = math.ceil(i * H_IMG / gh), math.ceil((i + 1) * H_IMG / gh)
        ri = border_index(torch.arange(v0 - r, v1 + r), H_IMG, border_type)
        for j in range(gw):
            u0, u1 = math.ceil(j * W_IMG / gw), math.ceil((j + 1) * W_IMG / gw)
            ci = border_index(torch.arange(u0 - r, u1 + r), W_IMG, border_type)
            crop = x[:, :, ri][:, :, :, ci]
            kern = field.kernels[i, j].to(x.dtype)
            s = (crop.shape[-2] + k, crop.shape[-1] + k)
            y = torch.fft.irfft2(torch.fft.rfft2(crop, s=s) * torch.fft.rfft2(kern, s=s), s=s)
            out[:, :, v0:v1, u0:u1] = y[..., 2 * r:2 * r + (v1 - v0), 2 * r:2 * r + (u1 - u0)]
    return out


def psnr(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor) -> float:
    mse = float(((a - b) ** 2 * mask).sum() / (mask.sum() * a.shape[1]))
    return 10 * math.log10(1.0 / mse) if mse > 0 else float("inf")


def seam_masks(grid, margin: int, band: int):
    """Interior mask, and the interior split into 'near a cell border' (within ``band`` px) / 'inside'."""
    gh, gw = grid
    v = torch.arange(H_IMG, dtype=torch.float64)[:, None]
    u = torch.arange(W_IMG, dtype=torch.float64)[None, :]
    interior = ((v >= margin) & (v < H_IMG - margin) & (u >= margin) & (u < W_IMG - margin)).to(torch.float64)
    near = torch.zeros(H_IMG, W_IMG, dtype=torch.bool)
    for i in range(1, gh):
        near |= ((v - (i * H_IMG / gh - 0.5)).abs() <= band).expand(H_IMG, W_IMG)
    for j in range(1, gw):
        near |= ((u - (j * W_IMG / gw - 0.5)).abs() <= band).expand(H_IMG, W_IMG)
    near = near.to(torch.float64)
    return interior, interior * near, interior * (1 - near)


def motion(seed: int, peaks):
    """Hand shake with at least 200 samples and no image point moving more than 0.25 px per step."""
    samples = 200
    corners = torch.tensor([[0, 0], [W_IMG - 1, 0], [0, H_IMG - 1], [W_IMG - 1, H_IMG - 1]], dtype=torch.float64)
    probe = torch.cat([corners, cell_centres((H_IMG, W_IMG), (12, 16)).reshape(-1, 2)])
    while True:
        t, rates, rot = hand_shake(seed, peaks, samples)
        hom = homographies(rot)
        d = displacements(hom, probe)
        step = float((d[:, 1:] - d[:, :-1]).norm(dim=-1).max())
        if step <= 0.25:
            break
        samples = int(math.ceil(samples * step / 0.24))
    centres = cell_centres((H_IMG, W_IMG), (12, 16)).reshape(-1, 2)
    k = 2 * (math.floor(float(displacements(hom, centres).abs().max())) + 1) + 1
    info = dict(
        samples=samples, step=step, k=k, extent=float(d.abs().max()),
        length=float((d[:, 1:] - d[:, :-1]).norm(dim=-1).sum(1).max()),
        angle=float(np.degrees(Rotation.from_matrix(rot[-1]).magnitude())), rates=rates,
    )
    return hom, info


JACOBIAN = "hat, overlap 1, Jacobian-weighted kernels"
SEED = "seed: hard regions, stitched"


def evaluate(x, hom, k, grids, shapes, border, band=8, seams=None, timing=None):
    """Interior PSNR per grid and model; optionally the seam split and the run times."""
    exact = projective_blur(x, hom, border_type=border, chunk=8)
    rows = []
    for grid in grids:
        interior, near, inside = seam_masks(grid, k, band)
        field = field_for(hom, grid, k)
        row = {"grid": f"{grid[0]}x{grid[1]}"}
        models = [(label, lambda f=field, w=window, o=overlap: spatially_variant_blur(x, f, border, w, o))
                  for label, window, overlap in shapes]
        models.append((SEED, lambda f=field: seed_stitched(x, f, border)))
        models.append((JACOBIAN, lambda g=grid: spatially_variant_blur(x, field_for(hom, g, k, jacobian=True), border)))
        for label, run in models:
            t0 = time.perf_counter()
            approx = run()
            if timing is not None:
                timing[(grid, label)] = time.perf_counter() - t0
            row[label] = psnr(approx, exact, interior)
            if seams is not None and grid != (1, 1):
                seams.append((row["grid"], label, psnr(approx, exact, near), psnr(approx, exact, inside)))
        rows.append(row)
        print(row["grid"], " ".join(f"{v:.2f}" for kk, v in row.items() if kk != "grid"), flush=True)
    return rows


def markdown_table(rows, cols, first="grid"):
    out = [f"| {first} | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for row in rows:
        out.append(f"| {row[first]} | " + " | ".join(f"{row[c]:.2f}" for c in cols) + " |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--peaks", type=float, nargs=3, default=(0.6, 0.8, 0.3),
                    help="peak |angular rate| about x, y, z in rad/s (hand shake: 0.3-1 about x and y, ~0.3 about z)")
    ap.add_argument("--sensitivity", action="store_true",
                    help="also tabulate 3x4 and 6x8 PSNR against the shake strength (peaks x 0.5, 1.5)")
    ap.add_argument("--border", default="reflect")
    ap.add_argument("--quick", action="store_true", help="fewer grids and windows")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "blur_fidelity.md"))
    args = ap.parse_args(argv)

    x = photo((H_IMG, W_IMG))
    hom, info = motion(args.seed, args.peaks)
    k, rates = info["k"], info["rates"]
    head = [
        f"scene: astronaut {H_IMG}x{W_IMG} RGB float64, f = {FOCAL:.0f} px, principal point at the centre, "
        f"exposure {EXPOSURE} s, seed {args.seed}",
        "motion: smooth random angular velocity (4 sinusoids of 2-12 Hz + an offset, per axis), rotation only; "
        "peak |w| = " + ", ".join(f"{a} {np.abs(rates[:, i]).max():.2f}" for i, a in enumerate("xyz"))
        + " rad/s (RMS " + ", ".join(f"{np.sqrt(np.mean(rates[:, i] ** 2)):.2f}" for i in range(3))
        + f"); rotation over the exposure {info['angle']:.2f} deg",
        f"S = {info['samples']} time samples (largest path step {info['step']:.3f} px); longest path "
        f"{info['length']:.1f} px, largest displacement {info['extent']:.1f} px; kernel size k = {k}",
        f"border {args.border}; PSNR (peak 1) over the interior: a margin of k = {k} px cropped",
    ]
    for line in head:
        print(line)

    grids = [(1, 1), (3, 4), (6, 8)] if args.quick else GRIDS
    shapes = WINDOW_SHAPES[:2] if args.quick else WINDOW_SHAPES
    band = 8
    seams, timing = [], {}
    t0 = time.perf_counter()
    rows = evaluate(x, hom, k, grids, shapes, args.border, band, seams, timing)
    total = time.perf_counter() - t0
    cols = [label for label, _, _ in shapes] + [SEED, JACOBIAN]

    seam_table = [f"| grid | model | within {band} px of a cell border | elsewhere | gap |", "|---|---|---:|---:|---:|"]
    for g, label, a, b in seams:
        if label in (WINDOW_SHAPES[0][0], WINDOW_SHAPES[1][0], WINDOW_SHAPES[4][0], SEED):
            seam_table.append(f"| {g} | {label} | {a:.2f} | {b:.2f} | {b - a:+.2f} |")
    time_cols = [label for label, _, _ in shapes]
    time_rows = [{"grid": f"{g[0]}x{g[1]}", **{c: timing[(g, c)] for c in time_cols}} for g in grids]

    sens = []
    if args.sensitivity:
        for scale in (0.5, 1.5):
            peaks = [p * scale for p in args.peaks]
            h2, i2 = motion(args.seed, peaks)
            print(f"sensitivity x{scale}: k = {i2['k']}, S = {i2['samples']}", flush=True)
            r2 = evaluate(x, h2, i2["k"], [(1, 1), (3, 4), (6, 8)], WINDOW_SHAPES[:1], args.border)
            sens.append((scale, peaks, i2, r2))
        sens.insert(1, (1.0, list(args.peaks), info, [r for r in rows if r["grid"] in ("1x1", "3x4", "6x8")]))

    text = ["# Blur fidelity: spatially_variant_blur vs projective_blur", ""] + [f"- {line}" for line in head]
    text += ["", "## Interior PSNR (dB)", ""] + markdown_table(rows, cols)
    text += ["", "## Seams: PSNR near internal cell borders vs elsewhere (dB, interior only)", ""] + seam_table
    if sens:
        text += ["", "## Shake strength: interior PSNR (dB), hat windows, overlap 1", "",
                 "| peaks x, y, z (rad/s) | longest path (px) | k | 1x1 | 3x4 | 6x8 | 3x4 Jacobian | 6x8 Jacobian |",
                 "|---|---:|---:|---:|---:|---:|---:|---:|"]
        for scale, peaks, i2, r2 in sens:
            lab = WINDOW_SHAPES[0][0]
            text.append(f"| {', '.join(f'{p:.2f}' for p in peaks)} | {i2['length']:.0f} | {i2['k']} | "
                        f"{r2[0][lab]:.2f} | {r2[1][lab]:.2f} | {r2[2][lab]:.2f} | {r2[1][JACOBIAN]:.2f} | {r2[2][JACOBIAN]:.2f} |")
    text += ["", "## spatially_variant_blur run time (s, float64, 2 CPU threads)", ""] + [
        line.replace(".2f", "") for line in markdown_table(time_rows, time_cols)]
    text += ["", f"Whole table: {total:.0f} s.", ""]
    text = "\n".join(text)
    print()
    print(text)
    write_results(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
