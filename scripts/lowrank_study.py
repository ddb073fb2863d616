"""Low-rank study of PSF fields: can a product convolution beat the grid of per-cell kernels?

Issue 11 asks whether a low-rank product convolution (Flicker & Schmidt 2005; Denis, Thiebaut,
Soulez, Becker, Mourya, "Fast approximations of shift-variant blur", IJCV 2015)::

    b = sum_r K_r * (a_r . x)          (R full-image FFT convolutions, smooth maps a_r)

can replace the grid of per-cell kernels of :func:`torchdeblur.spatially_variant_blur`. With
hat windows the grid *is* such a sum at full rank (``a_c = w_c``), and a rank-R SVD of the
kernel matrix (cells x k^2), ``K_c ~ sum_r U_cr B_r``, gives ``a_r = sum_c U_cr w_c``: the
product convolution of the rank-R field. Motion kernels are thin paths that move across the
field, so the plain SVD is not low rank; this script measures by how much, and how much a basis
that follows the paths gains:

1. plain SVD of the kernels;
2. kernels aligned first (each path shifted so that its centroid, or its mid-exposure point,
   sits on the kernel centre; integer and sub-pixel shifts), then the SVD. The shift has to be
   re-applied as a spatially-varying warp: here the input of each term is resampled at
   ``s(z) = z - delta(s(z))`` (delta interpolated bilinearly between cell centres, bicubic
   resampling of the image), ``b = sum_r B~_r * (a_r(s) x(s))``; the residual shift field is
   reported;
3. the paths themselves (cells x 2S matrix of ``d_s``), raw and with each path's centroid removed.

For each: the rank for 90/99/99.9 % of the Frobenius energy, the relative L2 error of the
kernels at given ranks, and the PSNR of ``b_R`` against the grid blur on a 768 x 1024 grey test
image carrying the same gh x gw kernels (the field squeezed onto it: its spatial variation per
pixel is H/768 times faster than in the photo, so warp errors there are pessimistic). The cost is
counted as FFT area at the photo's true size (the grid: forward + inverse transform of every
tile; rank R: R forward transforms and one inverse of their sum; kernel spectra cached in both)
and timed at 768 x 1024.

Fields (built with the package's own API, as ``torchdeblur bench`` / the README scenes do):
  (a) 12 MP (3024 x 4032) global shutter, iphone13-wide profile, 0.1 s of ``hand_shake(seed=0)``
      (the ``bench`` scene), grids 3 x 4 and 12 x 16;
  (b) 2 MP (1080 x 1920) rolling shutter, readout 25 ms, 0.02 s of fast shake (hand_shake with
      its RMS rates scaled until the kernels are 287 px, as the real field of issue 11), grids
      6 x 8 and 24 x 32.

Writes ``scripts/results/lowrank_study.md`` and prints the same.

    flock /tmp/torchdeblur-bench.lock python scripts/lowrank_study.py [--no-psnr]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchdeblur._fft import fast_size  # noqa: E402
from torchdeblur.blur import spatially_variant_blur  # noqa: E402
from torchdeblur.camera import Camera  # noqa: E402
from torchdeblur.data import hand_shake  # noqa: E402
from torchdeblur.engine import FieldOperator, kernel_support  # noqa: E402
from torchdeblur.field import PSFField  # noqa: E402
from torchdeblur.metrics import psnr  # noqa: E402
from torchdeblur.psf import psf_field, rasterize  # noqa: E402

ENERGIES = (0.90, 0.99, 0.999)
TEST_SIZE = (768, 1024)
RS_TARGET_EXTENT = 142.5  # px: kernels of 2 * (142 + 1) + 1 = 287 px, the real field of issue 11
PATH_TOL = 0.5  # px: the largest path error of a "good enough" rank-R path matrix


# ------------------------------------------------------------------------------------------
# fields
# ------------------------------------------------------------------------------------------


def global_shutter_field(grid):
    cam = Camera.from_profile("iphone13-wide", image_size=(3024, 4032))
    log = hand_shake(duration=1.0, seed=0)  # the `torchdeblur bench` scene: f = 3000 px, 0.1 s
    return psf_field(log, cam, (0.4, 0.5), grid=grid)


def rolling_shutter_camera():
    prof = Camera.from_profile("iphone13-wide")
    # a 1920 x 1080 video-mode frame of the same sensor and lens: pixel pitch 4032 / 1920 larger
    return Camera(focal_length_mm=prof.focal_length_mm, pixel_size_mm=prof.pixel_size_mm * 4032 / 1920,
                  image_size=(1080, 1920), cam_R_imu=prof.cam_R_imu, readout_time=0.025)


def rolling_shutter_field(grid, scale):
    rms = tuple(scale * r for r in (0.08, 0.08, 0.03))
    log = hand_shake(duration=0.3, rate=1000.0, rms=rms, seed=0)
    return psf_field(log, rolling_shutter_camera(), (0.1, 0.12), grid=grid)


def rs_scale():
    """Scale of hand_shake's RMS rates that makes the 6 x 8 field's paths reach RS_TARGET_EXTENT."""
    scale = 1.0
    for _ in range(4):
        ext = rolling_shutter_field((6, 8), scale).meta["max_displacement_px"]
        if abs(ext - RS_TARGET_EXTENT) < 0.3:
            break
        scale *= RS_TARGET_EXTENT / ext
    return scale


# ------------------------------------------------------------------------------------------
# decompositions
# ------------------------------------------------------------------------------------------


def eig_of_kernels(kern: torch.Tensor):
    """Eigen-decomposition of the Gram matrix K K^T of ``(N, k, k)`` kernels (sparse, float64).

    Returns ``lam`` (N,) descending = squared singular values, ``U`` (N, N) left singular vectors,
    ``diag`` (N,) = ||K_c||^2."""
    n = kern.shape[0]
    flat = kern.reshape(n, -1)
    r, c = flat.nonzero(as_tuple=True)
    m = sp.csr_matrix((flat[r, c].double().numpy(), (r.numpy(), c.numpy())), shape=tuple(flat.shape))
    g = (m @ m.T).toarray()
    lam, u = np.linalg.eigh(g)
    lam, u = np.clip(lam[::-1], 0, None), u[:, ::-1].copy()
    return lam, u, np.diag(g).copy()


def rank_for(lam: np.ndarray, frac: float) -> int:
    cum = np.cumsum(lam) / lam.sum()
    return int(np.argmax(cum >= frac - 1e-12)) + 1


def kernel_error(lam, u, diag, r):
    """(relative L2 error of the whole kernel set, worst relative error of one kernel) at rank r."""
    tail = lam[r:]
    total = math.sqrt(max(0.0, tail.sum() / lam.sum()))
    per_cell = (u[:, r:] ** 2 * tail).sum(1) if len(tail) else np.zeros(len(diag))
    return total, float(np.sqrt(np.clip(per_cell, 0, None) / diag).max())


def path_ranks(x: np.ndarray):
    """Ranks of an (N, 2S) path matrix: energy fractions and max point error <= PATH_TOL px."""
    u, s, vt = np.linalg.svd(x, full_matrices=False)
    lam = s**2
    out = {f: rank_for(lam, f) for f in ENERGIES}
    n, s2 = x.shape
    tol_rank = None
    for r in range(0, min(len(s), 60) + 1):
        approx = (u[:, :r] * s[:r]) @ vt[:r]
        err = np.linalg.norm((x - approx).reshape(n, s2 // 2, 2), axis=-1).max()
        if err <= PATH_TOL:
            tol_rank = r
            break
    out["tol"] = tol_rank
    return out


def shift_stats(delta: np.ndarray, centres: np.ndarray, spacing: float):
    """Magnitudes of the shift field (N, 2) over cell centres (N, 2) (u, v)."""
    mag = np.linalg.norm(delta, axis=1)
    spread = np.linalg.norm(delta - delta.mean(0), axis=1).max()
    a = np.c_[centres, np.ones(len(centres))]
    coef, *_ = np.linalg.lstsq(a, delta, rcond=None)
    affine_res = np.linalg.norm(delta - a @ coef, axis=1).max()
    return {"max": float(mag.max()), "spread": float(spread), "affine_res": float(affine_res), "spacing": spacing}


def neighbour_step(delta_grid: np.ndarray) -> float:
    """Largest change of the shift between adjacent cells, px."""
    steps = [0.0]
    if delta_grid.shape[0] > 1:
        steps.append(np.linalg.norm(np.diff(delta_grid, axis=0), axis=-1).max())
    if delta_grid.shape[1] > 1:
        steps.append(np.linalg.norm(np.diff(delta_grid, axis=1), axis=-1).max())
    return float(max(steps))


# ------------------------------------------------------------------------------------------
# product convolution b_R = sum_r B_r * (a_r(s) x(s)) on a test image
# ------------------------------------------------------------------------------------------


def _cell_grid(pos_u, pos_v, size, grid):
    """Normalised grid_sample coordinates (align_corners=True) of pixel positions in cell units
    (cell centres at integers 0..gw-1): bilinear interpolation between centres = hat windows."""
    (h, w), (gh, gw) = size, grid
    cu = (pos_u + 0.5) * gw / w - 0.5
    cv = (pos_v + 0.5) * gh / h - 0.5
    nu = 2 * cu / (gw - 1) - 1 if gw > 1 else torch.zeros_like(cu)
    nv = 2 * cv / (gh - 1) - 1 if gh > 1 else torch.zeros_like(cv)
    return torch.stack([nu, nv], -1)[None].float()


class ProductConv:
    """Rank-R product convolution of a ``(gh, gw)`` field on a ``(H, W)`` grey image.

    ``basis`` (R, k, k), ``coef`` (R, gh, gw) (the cells' coefficients, interpolated bilinearly
    between cell centres like the hat windows), ``delta`` (gh, gw, 2) (u, v) px shift of each
    cell's kernel (``None`` = no warp). Border: reflect, as the grid blur's default."""

    def __init__(self, x, basis, coef, delta=None):
        self.h, self.w = x.shape[-2:]
        k = basis.shape[-1]
        c = k // 2
        # the kernels' measured support, as the engine crops them
        (r0, r1), (c0, c1) = kernel_support(basis)
        top, bottom, left, right = max(0, r1 - 1 - c), max(0, c - r0), max(0, c1 - 1 - c), max(0, c - c0)
        self.offset = (top + c - r0, left + c - c0)
        self.basis = basis[:, r0:r1, c0:c1].float().contiguous()
        self.coef = coef.float()
        self.grid = tuple(coef.shape[1:])
        pv = torch.arange(-top, self.h + bottom, dtype=torch.float64)
        pu = torch.arange(-left, self.w + right, dtype=torch.float64)
        zv, zu = torch.meshgrid(pv, pu, indexing="ij")
        self.warp_s = 0.0
        if delta is None:
            self.sv, self.su = zv, zu
            self.xs = F.pad(x, (left, right, top, bottom), mode="reflect")[0, 0]
        else:
            dgrid = torch.as_tensor(delta, dtype=torch.float64).permute(2, 0, 1)[None]
            su, sv = zu.clone(), zv.clone()
            for _ in range(6):  # fixed point s = z - delta(s): the source point that lands on z
                d = F.grid_sample(dgrid, _cell_grid(su, sv, (self.h, self.w), self.grid).double(),
                                  mode="bilinear", padding_mode="border", align_corners=True)[0]
                su, sv = zu - d[0], zv - d[1]
            self.su, self.sv = su, sv
            pad = max(top, bottom, left, right) + int(math.ceil(float(np.abs(delta).max()))) + 4
            self.xpad = F.pad(x, (pad,) * 4, mode="reflect")
            hp, wp = self.xpad.shape[-2:]
            self.xgrid = torch.stack([2 * (su + pad) / (wp - 1) - 1, 2 * (sv + pad) / (hp - 1) - 1], -1)[None].float()
            t = time.perf_counter()
            self.xs = self.warp()
            self.warp_s = time.perf_counter() - t
        self.cgrid = _cell_grid(self.su, self.sv, (self.h, self.w), self.grid)
        er, ec = self.basis.shape[-2:]
        self.s = (fast_size(self.xs.shape[0] + er - 1), fast_size(self.xs.shape[1] + ec - 1))

    def warp(self):
        return F.grid_sample(self.xpad, self.xgrid, mode="bicubic", padding_mode="border", align_corners=True)[0, 0]

    def maps(self, r0, r1):
        return F.grid_sample(self.coef[None, r0:r1], self.cgrid, mode="bilinear", padding_mode="border",
                             align_corners=True)[0]

    def crop(self, spec):
        y = torch.fft.irfft2(spec, s=self.s)
        a, b = self.offset
        return y[a:a + self.h, b:b + self.w]

    def sweep(self, ranks, chunk=16):
        """``{R: b_R}`` for every R in ``ranks`` (one pass, spectra accumulated)."""
        acc = torch.zeros(self.s[0], self.s[1] // 2 + 1, dtype=torch.complex64)
        out, want = {}, sorted(set(ranks))
        for r0 in range(0, want[-1], chunk):
            r1 = min(r0 + chunk, want[-1])
            m = self.maps(r0, r1) * self.xs
            spec = torch.fft.rfft2(m, s=self.s) * torch.fft.rfft2(self.basis[r0:r1], s=self.s)
            for j in range(r1 - r0):
                acc += spec[j]
                if r0 + j + 1 in want:
                    out[r0 + j + 1] = self.crop(acc)
        return out

    def forward_fn(self, r):
        """One forward at rank r, kernel spectra and coefficient maps cached (as an engine would),
        the warp included when there is one."""
        kspec = torch.fft.rfft2(self.basis[:r], s=self.s)
        maps = self.maps(0, r)

        def fwd():
            xs = self.warp() if hasattr(self, "xpad") else self.xs
            spec = (torch.fft.rfft2(maps * xs, s=self.s) * kspec).sum(0)
            return self.crop(spec)

        return fwd


def test_image():
    from skimage.color import rgb2gray
    from skimage.data import astronaut
    from skimage.transform import resize

    img = resize(rgb2gray(astronaut()), TEST_SIZE, order=3, anti_aliasing=True)
    return torch.from_numpy(np.clip(img, 0, 1)).float()[None, None]


def warp_fn(x, maps=4):
    """One sample of a "sum of warps" operator in path coordinates,
    ``b = sum_s w_s x(y - d_s(y))`` with ``d_s(y) = sum_r P_r(s) a_r(y)``: the displacement map of
    the sample from ``maps`` coefficient maps, one bilinear resampling of the test image, and
    the weighted accumulation."""
    h, w = x.shape[-2:]
    v, u = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    base = torch.stack([u, v], -1)[None]
    amaps = 1e-3 * torch.rand(maps, h, w, 2)
    coef = torch.rand(maps)
    acc = torch.zeros_like(x)

    def one():
        g = base + torch.einsum("r,rhwc->hwc", coef, amaps)[None]
        acc.add_(F.grid_sample(x, g, mode="bilinear", padding_mode="border", align_corners=True), alpha=0.01)

    return one


def paired_median(fns, runs=3):
    """Median seconds of each callable, run in turn ``runs`` times after a warm-up each, so that load
    from other processes on a shared machine hits all of them alike."""
    for fn in fns.values():
        fn()
    times = {key: [] for key in fns}
    for _ in range(runs):
        for key, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[key].append(time.perf_counter() - t)
    return {key: sorted(ts)[len(ts) // 2] for key, ts in times.items()}


# ------------------------------------------------------------------------------------------
# cost at the photo's size
# ------------------------------------------------------------------------------------------


def grid_fft_area(kernels, size):
    """Sum over the engine's tiles of their transform area (FieldOperator at the photo's size)."""
    op = FieldOperator(kernels[None], size, method="fft", max_bytes=1)
    return sum(rg.cells.numel() * cg.cells.numel() * rg.nfft * cg.nfft for rg in op.rows for cg in op.cols)


def full_fft_area(kernels, size):
    """Transform area of one whole-image convolution with kernels of the measured support."""
    (r0, r1), (c0, c1) = kernel_support(kernels)
    return fast_size(size[0] + 2 * (r1 - r0 - 1)) * fast_size(size[1] + 2 * (c1 - c0 - 1))


# ------------------------------------------------------------------------------------------


def study(name, field, x, do_psnr, log):
    gh, gw = field.grid
    n = gh * gw
    k = field.kernel_size
    h, w = field.image_size
    paths = field.paths.reshape(n, -1, 2).double()
    wts = field.weights.reshape(n, -1).double()
    s = paths.shape[1]
    arc = (paths[:, 1:] - paths[:, :-1]).norm(dim=-1).sum(-1)
    t0 = time.perf_counter()
    info = {"name": name, "grid": (gh, gw), "n": n, "k": k, "size": (h, w), "S": s,
            "arc": (float(arc.min()), float(arc.max())), "extent": field.meta["max_displacement_px"]}

    reps = {}
    kern = field.kernels.reshape(n, k, k)
    lam, u, diag = eig_of_kernels(kern)
    reps["plain"] = dict(k=k, lam=lam, u=u, diag=diag, kern=kern, delta=None)
    centroid = (wts[..., None] * paths).sum(1) / wts.sum(1)[:, None]
    mid = 0.5 * (paths[:, (s - 1) // 2] + paths[:, s // 2])
    for dname, d in (("centroid", centroid), ("mid-exposure", mid)):
        for kind, dd in (("int", d.round()), ("sub-px", d)):
            ka = rasterize(paths - dd[:, None], wts, dtype=torch.float32)
            la, ua, dga = eig_of_kernels(ka)
            reps[f"aligned {dname} {kind}"] = dict(k=ka.shape[-1], lam=la, u=ua, diag=dga, kern=ka, delta=dd.numpy())
    info["reps"] = reps

    centres = field.centres().reshape(n, 2).numpy()
    spacing = min(h / gh, w / gw)
    info["shift"] = {key: shift_stats(r["delta"], centres, spacing) | {"step": neighbour_step(r["delta"].reshape(gh, gw, 2))}
                     for key, r in reps.items() if r["delta"] is not None and key.endswith("sub-px")}
    raw = paths.reshape(n, -1).numpy()
    shapes = (paths - centroid[:, None]).reshape(n, -1).numpy()
    info["paths"] = {"raw": path_ranks(raw), "minus centroid": path_ranks(shapes)}

    # cost at the photo's true size
    ag = grid_fft_area(field.kernels, (h, w))
    info["cost"] = {"grid_area": ag, "full_area": {key: full_fft_area(r["kern"], (h, w)) for key, r in reps.items()}}
    log(f"  {name}: decompositions {time.perf_counter() - t0:.1f} s")

    if do_psnr:
        t0 = time.perf_counter()
        fsq = PSFField.from_kernels(field.kernels, TEST_SIZE)
        b_grid = spatially_variant_blur(x, fsq)[0, 0]
        be = int(2 * ag / info["cost"]["full_area"]["plain"]) - 1  # break-even rank
        ranks = sorted({r for r in (1, 2, 4, 8, 16, 32, 64, 128, 256) if r < n}
                       | ({n} if n <= 64 else set()) | ({be} if 1 <= be < n else set()))
        # the aligned basis shown is the sub-pixel centroid one (both alignments give similar ranks)
        psnrs, fns, rr = {}, {"grid": lambda: spatially_variant_blur(x, fsq)}, min(8, ranks[-1])
        for key in ("plain", "aligned centroid sub-px"):
            r = reps[key]
            rk = r["kern"]
            uu = torch.from_numpy(r["u"][:, :ranks[-1]].copy())
            basis = torch.einsum("cr,cij->rij", uu.to(rk.dtype), rk)
            coef = uu.T.reshape(-1, gh, gw)
            delta = None if r["delta"] is None else r["delta"].reshape(gh, gw, 2)
            pc = ProductConv(x, basis, coef, delta)
            res = pc.sweep(ranks)
            psnrs[key] = {q: float(psnr(b, b_grid)) for q, b in res.items()}
            if key == "plain" and n in res:
                info["check_full_rank_maxdiff"] = float((res[n] - b_grid).abs().max())
            del res
            fns[(key, 1)] = pc.forward_fn(1)
            fns[(key, rr)] = pc.forward_fn(rr)
            if delta is not None:
                fns["warp"] = pc.warp
        fns["sample"] = warp_fn(x, info["paths"]["raw"]["tol"] or 4)
        t = paired_median(fns)
        timing = {key: {"t1": t[(key, 1)], "slope": (t[(key, rr)] - t[(key, 1)]) / max(rr - 1, 1)}
                  for key in ("plain", "aligned centroid sub-px")}
        timing["aligned centroid sub-px"]["warp"] = t["warp"]
        info["psnr"] = psnrs
        info["time"] = {"grid": t["grid"], **timing, "warp": t["sample"]}
        info["psnr_ranks"] = ranks
        log(f"  {name}: PSNR and timing {time.perf_counter() - t0:.1f} s")
    return info


def fmt_rank(r, n):
    return f"{r}" if r is not None else f">{min(n, 60)}"


def report(infos, total_s, rs_scale_used):
    L = ["# Low-rank study of PSF fields (issue 11)", ""]
    L.append("Generated by `scripts/lowrank_study.py` "
             f"(total {total_s:.0f} s on this machine). Ranks are for the Frobenius energy of the kernel "
             "matrix (cells x k^2, uncentred: what a product convolution `b = sum_r K_r * (a_r . x)` "
             "truncates); \"aligned\" kernels are re-rasterized from their paths shifted so that the "
             "centroid (or the mid-exposure point) is on the kernel centre, by a rounded (int) or exact "
             "(sub-px) shift.")
    L.append("")
    L.append("Fields:")
    for i in infos:
        L.append(f"- **{i['name']}**: {i['size'][0]}x{i['size'][1]}, {i['grid'][0]}x{i['grid'][1]} = {i['n']} cells, "
                 f"k = {i['k']}, paths reach {i['extent']:.1f} px, arc length {i['arc'][0]:.0f}-{i['arc'][1]:.0f} px, "
                 f"S = {i['S']} samples")
    L.append(f"  (rolling shutter: hand_shake(seed=0) RMS rates x {rs_scale_used:.1f} = "
             f"({0.08 * rs_scale_used:.2f}, {0.08 * rs_scale_used:.2f}, {0.03 * rs_scale_used:.2f}) rad/s, "
             "band 2-12 Hz; exposure 0.1-0.12 s of the log plus up to 25 ms readout)")
    L.append("")

    L.append("## 1. Rank for 90 / 99 / 99.9 % of the energy, and the kernel error at that rank")
    L.append("")
    L.append("| field | cells | basis | k | R90 | R99 | R99.9 | rel. L2 error at R = 1 / 4 / 16 | worst cell at R99 |")
    L.append("|---|---:|---|---:|---:|---:|---:|---|---:|")
    for i in infos:
        for key, r in i["reps"].items():
            rs = [rank_for(r["lam"], f) for f in ENERGIES]
            errs = [kernel_error(r["lam"], r["u"], r["diag"], min(q, i["n"]))[0] for q in (1, 4, 16)]
            worst = kernel_error(r["lam"], r["u"], r["diag"], rs[1])[1]
            L.append(f"| {i['name']} | {i['n']} | {key} | {r['k']} | {rs[0]} | {rs[1]} | {rs[2]} | "
                     + " / ".join(f"{100 * e:.1f} %" for e in errs) + f" | {100 * worst:.0f} % |")
    L.append("")
    L.append(f"Path matrix (cells x 2S, the displacements d_s): rank for 90 / 99 / 99.9 % energy, and the "
             f"rank at which no path point is off by more than {PATH_TOL} px:")
    L.append("")
    L.append("| field | cells | paths | R90 | R99 | R99.9 | R(max err <= 0.5 px) |")
    L.append("|---|---:|---|---:|---:|---:|---:|")
    for i in infos:
        for key, p in i["paths"].items():
            L.append(f"| {i['name']} | {i['n']} | {key} | {p[0.9]} | {p[0.99]} | {p[0.999]} | {fmt_rank(p['tol'], i['n'])} |")
    L.append("")
    L.append("Shift field that an aligned decomposition must re-apply as a warp (sub-px shifts; `spread` = "
             "largest distance from the mean shift, `affine res.` = largest residual of an affine fit over "
             "the cell centres, `step` = largest change between adjacent cells):")
    L.append("")
    L.append("| field | alignment | max shift px | spread px | affine res. px | step px (cell = px) |")
    L.append("|---|---|---:|---:|---:|---:|")
    for i in infos:
        for key, st in i["shift"].items():
            L.append(f"| {i['name']} | {key.replace('aligned ', '')} | {st['max']:.1f} | {st['spread']:.1f} | "
                     f"{st['affine_res']:.2f} | {st['step']:.1f} ({st['spacing']:.0f}) |")
    L.append("")

    L.append("## 2. Forward cost at the photo's size (FFT area) and the rank it would allow")
    L.append("")
    L.append("Grid: forward + inverse transform of every tile (`2 A_grid`). Rank R: R forward transforms "
             "of the whole padded image and one inverse of their sum (`(R + 1) A_full`). Kernel spectra "
             "cached in both; the aligned form adds one resampling of the image.")
    L.append("")
    L.append("| field | grid FFT area / one full-image FFT | break-even rank | plain R99 cost / grid | aligned R99 cost / grid |")
    L.append("|---|---:|---:|---:|---:|")
    for i in infos:
        c = i["cost"]
        ag, af = c["grid_area"], c["full_area"]["plain"]
        ka = "aligned centroid sub-px"
        r99p = rank_for(i["reps"]["plain"]["lam"], 0.99)
        r99a = rank_for(i["reps"][ka]["lam"], 0.99)
        be = int(2 * ag / af) - 1
        L.append(f"| {i['name']} | {ag / af:.1f} | {be} | {(r99p + 1) * af / (2 * ag):.1f} | "
                 f"{(r99a + 1) * c['full_area'][ka] / (2 * ag):.1f} |")
    L.append("")

    if "psnr" in infos[0]:
        L.append(f"## 3. PSNR of b_R against the grid blur, {TEST_SIZE[0]}x{TEST_SIZE[1]} grey test image")
        L.append("")
        L.append("The field's kernels on a smaller image (its spatial variation squeezed, warp errors "
                 "pessimistic); dB, whole image. The aligned rows include the warp.")
        L.append("")
        allr = sorted({r for i in infos for r in i["psnr_ranks"]})
        L.append("| field | basis | " + " | ".join(f"R={r}" for r in allr) + " |")
        L.append("|---|---|" + "---:|" * len(allr))
        for i in infos:
            for key, ps in i["psnr"].items():
                L.append(f"| {i['name']} | {key} | " + " | ".join(f"{ps[r]:.1f}" if r in ps else "" for r in allr) + " |")
        L.append("")
        L.append(f"Time at {TEST_SIZE[0]}x{TEST_SIZE[1]} (grey; medians of 3 runs taken in turn, so that load hits all alike): the grid blur "
                 "(`spatially_variant_blur`, overlap 1) against the product convolution, `t(R) = t(1) + (R - 1) x slope`, "
                 "kernel spectra and coefficient maps cached.")
        L.append("")
        L.append("| field | grid s | plain t(1) s | plain per term s | plain at R99 s | aligned t(1) s (warp s) | aligned per term s | aligned at R99 s | sum of warps s (est.) |")
        L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for i in infos:
            t = i["time"]
            p, a = t["plain"], t["aligned centroid sub-px"]
            r99p = rank_for(i["reps"]["plain"]["lam"], 0.99)
            r99a = rank_for(i["reps"]["aligned centroid sub-px"]["lam"], 0.99)
            L.append(f"| {i['name']} | {t['grid']:.3f} | {p['t1']:.3f} | {p['slope']:.3f} | {p['t1'] + (r99p - 1) * p['slope']:.2f} | "
                     f"{a['t1']:.3f} ({a['warp']:.3f}) | {a['slope']:.3f} | {a['t1'] + (r99a - 1) * a['slope']:.2f} | "
                     f"{math.ceil(i['arc'][1]) * t['warp']:.2f} |")
        chk = [f"{i['name']}: {i['check_full_rank_maxdiff']:.1e}" for i in infos if "check_full_rank_maxdiff" in i]
        if chk:
            L.append("")
            L.append("Check: the plain product convolution at full rank reproduces the grid blur (max abs "
                     "difference " + ", ".join(chk) + ").")
        L.append("")
        L.append("`sum of warps`: the operator a path-coordinate basis leads to, `b = sum_s w_s x(y - d_s(y))` "
                 "with `d_s(y) = sum_r P_r(s) a_r(y)` from the low-rank path maps (the structure of "
                 "`projective_blur`, with path maps instead of homographies): one sample per pixel of arc length of "
                 "the longest path, each a displacement map from 3-4 coefficient maps, a bilinear resampling and an "
                 f"accumulation ({1e3 * min(i['time']['warp'] for i in infos):.0f}-"
                 f"{1e3 * max(i['time']['warp'] for i in infos):.0f} ms each here; timed, not run to the end, and its "
                 "accuracy not measured). Times are from a 2-core machine shared with other work: read them as a "
                 "rough guide, the FFT areas above as the cost.")
        L.append("")
    L += conclusion(infos)
    return L


def conclusion(infos):
    ka = "aligned centroid sub-px"

    def r99(i, key):
        return rank_for(i["reps"][key]["lam"], 0.99)

    def best_aligned(i):
        return min((r99(i, key), key) for key in i["reps"] if key != "plain")

    def be(i):
        return int(2 * i["cost"]["grid_area"] / i["cost"]["full_area"]["plain"]) - 1

    def at_rank(i, key, r):
        ps = i.get("psnr", {}).get(key, {})
        below = [q for q in ps if q <= r]
        return (max(below), ps[max(below)]) if below else (None, None)

    L = ["## Conclusion", ""]
    ranks = ", ".join(f"{r99(i, 'plain')}/{i['n']}" for i in infos)
    err16 = [kernel_error(i["reps"]["plain"]["lam"], i["reps"]["plain"]["u"], i["reps"]["plain"]["diag"], 16)[0]
             for i in infos if i["n"] > 16]
    L.append(f"- **Plain SVD: not low rank.** Rank for 99 % of the energy: {ranks} (the four fields above); at "
             f"rank 16 the kernels of the denser fields are still {100 * min(err16):.0f}-{100 * max(err16):.0f} % off "
             "in L2 (issue 11 quotes 36/48 and 152/768 on a real rolling-shutter field; this synthetic fast shake "
             "is less compressible still). A thin path that moves or bends by a pixel or two overlaps little with "
             "its neighbour's, so each cell needs nearly its own basis kernel.")
    gains = ", ".join(f"{r99(i, 'plain')} -> {best_aligned(i)[0]}" for i in infos)
    spreads = [i["shift"][ka]["spread"] for i in infos]
    L.append(f"- **Aligned first: a small gain.** The best alignment (sub-pixel beats integer; centroid and "
             f"mid-exposure point are alike) moves R99 {gains}. What is left after removing the translation is "
             "the change of the path's shape (length, direction, curvature; with a rolling shutter each row sees "
             "another segment of the trajectory), which translation cannot absorb. And the shift comes back as "
             f"a warp: the shift field spreads {min(spreads):.0f}-{max(spreads):.0f} px around its mean, not affine "
             "(residuals in the table), and at full rank the warped form alone differs from the grid blur "
             "(the aligned rows' last PSNR).")
    parts = []
    for i in infos:
        q, pp = at_rank(i, "plain", be(i))
        _, pa = at_rank(i, ka, be(i))
        cost = f"break-even rank {be(i)}"
        if q is not None:
            cost += f" (PSNR there vs the grid: {pp:.0f} dB plain, {pa:.0f} dB aligned, at R = {q})"
        parts.append(f"{i['name']}: {cost}")
    reach = []
    for i in infos:
        ps = i.get("psnr", {}).get("plain", {})
        ok = [q for q in sorted(ps) if ps[q] >= 40.0]
        if ps:
            reach.append(f"R = {ok[0]} ({ok[0] / max(be(i), 1):.0f}x)" if ok else f"none up to R = {max(ps)}")
    cheapest = min(infos, key=lambda i: (r99(i, "plain") + 1) / (be(i) + 1))
    L.append("- **Cost: the product convolution does not pay here.** A rank-R product convolution costs R + 1 "
             "whole-image transforms, the grid 2 x (its tile area / one image), so: " + "; ".join(parts) + "."
             + (" The plain basis first reaches 40 dB against the grid at " + "; ".join(
                 f"{n}: {r}" for n, r in zip((i["name"] for i in infos), reach))
                + " (in brackets: times the break-even rank)." if reach else "")
             + f" The closest case is {cheapest['name']} (R99 = {r99(cheapest, 'plain')} for a break-even "
             f"rank of {be(cheapest)}).")
    tol = ", ".join(str(i["paths"]["raw"]["tol"]) for i in infos)
    text = (f"- **Where low rank does hold: the paths.** The path matrix (cells x 2S) needs rank {tol} for "
            f"every path point within {PATH_TOL} px (3 matches the rotation's three degrees of freedom; the "
            "rolling-shutter fields need one more). So a field is *described* by 3-4 smooth coefficient maps and basis "
            "paths: cheap to store, to interpolate between cells along the paths (instead of blending kernels), "
            "and to rasterize kernels for any grid. Applied directly it is a sum of warps, one per pixel of arc "
            "length, not a few convolutions")
    if "time" in infos[0]:
        est = [(i["name"], math.ceil(i["arc"][1]) * i["time"]["warp"], i["time"]["grid"]) for i in infos]
        text += (": estimated at " + ", ".join(f"{e:.2f} s against the grid's {g:.2f} s ({n})" for n, e, g in est)
                 + ". It can only compete where the grid is expensive (dense fields of long kernels) and "
                 "warps are cheap (GPU sampling); its accuracy and adjoint are not measured here.")
    else:
        text += "."
    L.append(text)
    L.append("- **So:** keep the grid (tiles sized by the measured kernel support) as the forward engine. A "
             "low-rank product convolution can only pay for smooth, compact PSF families (optics, defocus, "
             "short blur whose kernels overlap from cell to cell), not for motion paths of tens to hundreds of "
             "px; the low-rank structure of motion fields is in their paths, which points to a sum of warps "
             "(measure it against `projective_blur` before building it), not to R convolutions.")
    L.append("")
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-psnr", action="store_true", help="ranks and FFT areas only (no blur on the test image)")
    ap.add_argument("--out", default=str(ROOT / "scripts" / "results" / "lowrank_study.md"))
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    x = None if args.no_psnr else test_image()
    if x is not None:  # warm-up: thread pool, FFT plans
        torch.fft.irfft2(torch.fft.rfft2(x, s=(1024, 1280)), s=(1024, 1280))
        warp_fn(x)()
    scale = rs_scale()
    specs = [
        ("12MP GS 3x4", lambda: global_shutter_field((3, 4))),
        ("12MP GS 12x16", lambda: global_shutter_field((12, 16))),
        ("2MP RS 6x8", lambda: rolling_shutter_field((6, 8), scale)),
        ("2MP RS 24x32", lambda: rolling_shutter_field((24, 32), scale)),
    ]
    infos = []
    with torch.no_grad():
        for name, build in specs:
            t = time.perf_counter()
            field = build()
            log(f"{name}: field {time.perf_counter() - t:.1f} s, k = {field.kernel_size}")
            infos.append(study(name, field, x, not args.no_psnr, log))
            del field
    lines = report(infos, time.perf_counter() - t_all, scale)
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
