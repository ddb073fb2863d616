"""Tests of the operator engine: measured kernel support, chunking, cached spectra, the regions driver."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchdeblur.blur import BORDER_TYPES, spatially_variant_blur, spatially_variant_blur_adjoint
from torchdeblur.engine import (
    REGION_WORK_LIMIT,
    FieldOperator,
    deconvolve_regions,
    filter_regions,
    filter_saving,
    kernel_support,
    region_grid,
    support_radius,
)
from torchdeblur.errors import InputValueError, TorchDeblurWarning
from torchdeblur.field import PSFField

pytestmark = pytest.mark.usefixtures("one_thread")


def sparse_kernels(b, gh, gw, k, seed=0, dtype=torch.float64):
    """Thin random paths off the centre: mass only right of and above the centre, in a few rows."""
    g = torch.Generator().manual_seed(seed)
    kern = torch.zeros(b, gh, gw, k, k, dtype=dtype)
    c = k // 2
    for i in range(gh):
        for j in range(gw):
            rows = torch.randint(max(c - 2, 0), c + 1, (4,), generator=g)
            cols = torch.randint(c, k, (4,), generator=g)
            kern[:, i, j, rows, cols] = torch.rand(b, 4, generator=g, dtype=dtype)
    return kern / kern.sum((-2, -1), keepdim=True)


def dense_blur(x, kernels, border_type, window="hat", overlap=1.0):
    """``sum_ij K_ij * (w_ij . P x)`` with full-image convolutions, the uncropped kernels and
    a full radius of padding: the definition the engine's cropped tiles must reproduce."""
    from torchdeblur.windows import border_index, gather_padded, partition_windows

    b, c, h, w = x.shape
    gh, gw, k = kernels.shape[1], kernels.shape[2], kernels.shape[-1]
    r = k // 2
    ri = border_index(torch.arange(-r, h + r), h, border_type)
    ci = border_index(torch.arange(-r, w + r), w, border_type)
    xp = gather_padded(gather_padded(x, -2, ri), -1, ci)
    wr = partition_windows(h, gh, window=window, overlap=overlap, margin=r).dense()
    wc = partition_windows(w, gw, window=window, overlap=overlap, margin=r).dense()
    out = torch.zeros_like(x)
    for i in range(gh):
        for j in range(gw):
            piece = xp * (wr[i][:, None] * wc[j][None, :])
            kern = kernels[:, i, j].flip(-2, -1)[:, None]  # conv2d correlates: flip for true convolution
            blurred = torch.cat([torch.nn.functional.conv2d(piece[n:n + 1].transpose(0, 1), kern[min(n, kern.shape[0] - 1):][:1])
                                 .transpose(0, 1) for n in range(b)])
            out += blurred
    return out


def test_kernel_support_and_radius_are_measured():
    kern = torch.zeros(2, 9, 9)
    kern[0, 4, 4:8] = 1.0
    kern[1, 2, 4] = 1.0
    assert kernel_support(kern) == ((2, 5), (4, 8))
    assert support_radius(kern) == 3
    op = FieldOperator(kern.reshape(1, 1, 2, 9, 9), (20, 30), dtype=torch.float64)
    # b(x) = sum_d K[c + d] x(x - d): rows up to 2 above the centre read 0 below, columns right read left
    assert op.margins == (0, 2, 3, 0)
    assert op.domain == (22, 33) and op.extent == (3, 4)


@pytest.mark.parametrize("border_type", BORDER_TYPES)
@pytest.mark.parametrize("size,grid,k,batched", [((23, 31), (2, 3), 9, False), ((24, 30), (3, 2), 11, True)])
def test_cropped_support_matches_the_dense_definition(border_type, size, grid, k, batched):
    h, w = size
    kern = sparse_kernels(2 if batched else 1, *grid, k, seed=k)
    x = torch.rand(2, 3, h, w, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    field = PSFField(kern if batched else kern[0], size)
    ref = dense_blur(x, kern, border_type)
    for method in ("fft", "direct"):
        torch.testing.assert_close(spatially_variant_blur(x, field, border_type=border_type, method=method), ref,
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize("border_type", BORDER_TYPES)
def test_adjoint_with_asymmetric_margins(border_type):
    kern = sparse_kernels(1, 3, 2, 13, seed=2)
    field = PSFField(kern[0], (29, 22))
    g = torch.Generator().manual_seed(3)
    x, y = torch.randn(2, 2, 29, 22, generator=g, dtype=torch.float64).unbind(0)
    lhs = (spatially_variant_blur(x[None], field, border_type=border_type) * y[None]).sum()
    rhs = (x[None] * spatially_variant_blur_adjoint(y[None], field, border_type=border_type)).sum()
    assert abs(float(lhs - rhs)) <= 1e-12 * float(lhs.abs())


def test_chunks_and_cache_do_not_change_the_result(monkeypatch):
    import torchdeblur.forward.engine as engine

    kern = sparse_kernels(1, 4, 5, 15, seed=4)
    g = torch.Generator().manual_seed(5)
    big = FieldOperator(kern, (40, 50), dtype=torch.float64, tiling="windows")
    monkeypatch.setattr(engine, "SPECTRA_BYTES", 0)
    small = FieldOperator(kern, (40, 50), dtype=torch.float64, max_bytes=1, tiling="windows")  # a tile per chunk, none cached
    blocks = FieldOperator(kern, (40, 50), dtype=torch.float64, tiling="blocks")  # nothing cached
    assert big._cache and not small._cache and not blocks._cache
    x = torch.randn(2, 3, *big.domain, generator=g, dtype=torch.float64)
    y = torch.randn(2, 3, 40, 50, generator=g, dtype=torch.float64)
    for op in (small, blocks):
        torch.testing.assert_close(op.forward(x), big.forward(x), rtol=0, atol=1e-13)
        torch.testing.assert_close(op.adjoint(y), big.adjoint(y), rtol=0, atol=1e-13)
    assert not blocks._spectra
    assert len(list(small._chunks(small.rows[0], small.cols[0], 6))) == small.rows[0].cells.numel() * small.cols[0].cells.numel()


@pytest.mark.parametrize("window,overlap", [("hat", 1.0), ("hat", 0.5), ("cosine", 1.0), ("hat", 0.0)])
@pytest.mark.parametrize("size,grid,k,batched", [((23, 31), (2, 3), 9, False), ((24, 30), (3, 2), 11, True),
                                                  ((40, 52), (4, 5), 5, True), ((17, 16), (1, 1), 7, False)])
def test_blocks_are_the_windows_operator(window, overlap, size, grid, k, batched):
    kern = sparse_kernels(2 if batched else 1, *grid, k, seed=k + grid[0])
    windows = FieldOperator(kern, size, window=window, overlap=overlap, dtype=torch.float64, method="fft", tiling="windows")
    blocks = FieldOperator(kern, size, window=window, overlap=overlap, dtype=torch.float64, method="fft", tiling="blocks")
    assert (windows.tiling, blocks.tiling) == ("windows", "blocks")
    assert [(b.start, b.stop) for b in blocks.rows][0][0] == 0 and blocks.rows[-1].stop == blocks.domain[0]
    assert all(p.stop == q.start for p, q in zip(blocks.cols, blocks.cols[1:]))  # blocks partition the domain
    g = torch.Generator().manual_seed(9)
    x = torch.randn(2, 3, *blocks.domain, generator=g, dtype=torch.float64)
    y = torch.randn(2, 3, *size, generator=g, dtype=torch.float64)
    torch.testing.assert_close(blocks.forward(x), windows.forward(x), rtol=0, atol=1e-12)
    torch.testing.assert_close(blocks.adjoint(y), windows.adjoint(y), rtol=0, atol=1e-12)
    lhs, rhs = (blocks.forward(x) * y).sum(), (x * blocks.adjoint(y)).sum()
    assert abs(float(lhs - rhs)) <= 1e-12 * float(lhs.abs())


@pytest.mark.parametrize("values", [1, 600, None])
def test_blocks_in_batches_and_one_at_a_time_are_one_operator(monkeypatch, values):
    """Issue 32: small blocks go through the transforms in batches of their kind (their tensor
    operations' fixed cost was most of a coarse level's time); one at a time (``BATCH_VALUES`` 1),
    in several batches a kind (600) and as they come, it is the same operator and its transpose."""
    from torchdeblur.forward import tiles

    kern = sparse_kernels(2, 5, 6, 9, seed=4)
    size = (57, 71)
    reference = FieldOperator(kern, size, dtype=torch.float64, method="fft", tiling="windows")
    if values is not None:
        monkeypatch.setattr(tiles, "BATCH_VALUES", values)
    op = FieldOperator(kern, size, dtype=torch.float64, method="fft", tiling="blocks")
    kinds = {(len(r.cells), r.stop - r.start, len(c.cells), c.stop - c.start) for r in op.rows for c in op.cols}
    if values == 1:
        assert not op._batches and len(op._blocks) == len(op.rows) * len(op.cols)
    else:
        assert not op._blocks and sum(len(r.starts) * len(c.starts) for r, c in op._batches) == len(op.rows) * len(op.cols)
        assert len(op._batches) > len(kinds) if values == 600 else len(op._batches) == len(kinds)
    g = torch.Generator().manual_seed(3)
    x = torch.randn(2, 3, *op.domain, generator=g, dtype=torch.float64)
    y = torch.randn(2, 3, *size, generator=g, dtype=torch.float64)
    torch.testing.assert_close(op.forward(x), reference.forward(x), rtol=0, atol=1e-12)
    torch.testing.assert_close(op.adjoint(y), reference.adjoint(y), rtol=0, atol=1e-12)


def test_blocks_merge_the_pieces_at_window_centres():
    # hat windows at overlap 1: a window is alone only at its centre sample; that sample joins a block
    op = FieldOperator(sparse_kernels(1, 3, 4, 9), (300, 400), dtype=torch.float64, tiling="blocks")
    assert [b.cells for b in op.rows] == [(0,), (0, 1), (1, 2), (2,)]
    assert [b.cells for b in op.cols] == [(0,), (0, 1), (1, 2), (2, 3), (3,)]


def test_auto_tiling_takes_the_lesser_work():
    from torchdeblur.engine import transform_work

    chosen = {}
    for size, grid in (((600, 800), (3, 4)), ((240, 320), (12, 16))):
        kern = sparse_kernels(1, *grid, 15, dtype=torch.float32)
        ops = {t: FieldOperator(kern, size, method="fft", tiling=t) for t in ("windows", "blocks")}
        work = {t: transform_work(op.rows, op.cols, t) for t, op in ops.items()}
        chosen[grid] = FieldOperator(kern, size, method="fft").tiling
        assert chosen[grid] == min(work, key=work.get)
    # large cells: blocks; many small cells: the blocks' tensor operations outweigh their fewer pixels
    assert chosen == {(3, 4): "blocks", (12, 16): "windows"}
    assert FieldOperator(sparse_kernels(1, 3, 4, 9, dtype=torch.float32), (600, 800)).tiling == "windows"  # direct


def test_gradcheck_through_blocks():
    kern = torch.rand(1, 2, 3, 5, 5, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    kern.add_(0.1).requires_grad_(True)  # every entry non-zero: a perturbation cannot change the measured support
    x = torch.rand(1, 1, 12, 14, dtype=torch.float64, requires_grad=True)

    def blur(a, k):
        op = FieldOperator(k, (8, 10), dtype=torch.float64, method="fft", tiling="blocks")
        return op.forward(a[..., : op.domain[0], : op.domain[1]])

    assert torch.autograd.gradcheck(blur, (x, kern))


def test_gradcheck_through_cropped_tiles():
    kern = sparse_kernels(1, 2, 2, 7, seed=6)
    field = PSFField(kern[0], (11, 13))
    x = torch.rand(1, 1, 11, 13, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a: spatially_variant_blur(a, field, border_type="reflect", method="fft"), (x,))


def test_regions_in_chunks_equal_regions_at_once():
    kern = sparse_kernels(2, 3, 4, 9, seed=7)
    field = PSFField(kern, (37, 53))
    x = torch.rand(2, 3, 37, 53, generator=torch.Generator().manual_seed(8), dtype=torch.float64)
    seen = []

    def solve(tiles, psfs):
        seen.append(tiles.shape[0])
        return tiles * psfs.sum((-2, -1))[:, None, None, None] + psfs[:, None, :1, :1]

    once = deconvolve_regions(x, field, solve)
    chunked = deconvolve_regions(x, field, solve, max_bytes=1)
    torch.testing.assert_close(chunked, once, rtol=0, atol=1e-14)
    assert seen[0] == 2 * 12 and seen[1:] == [2] * 12  # all cells at once, then one cell (both images) a chunk
    # the identity solver returns the image: the windows sum to one
    torch.testing.assert_close(deconvolve_regions(x, field, lambda t, p: t, max_bytes=1), x, rtol=0, atol=1e-13)


@pytest.mark.parametrize("method,options", [
    ("wiener", {}), ("wiener", {"border": "masked", "num_iter": 3}), ("wiener", {"saturation": 0.9, "num_iter": 3}),
    ("hyper_laplacian", {"solver": "regions", "num_iter": 2}), ("unsupervised_wiener", {"num_iter": 20, "min_num_iter": 18, "generator": 0}),
])
def test_region_solvers_leave_the_image_alone_when_its_tiles_are_views(monkeypatch, method, options):
    # a chunk of one cell hands the solver views of the image, not copies
    import torchdeblur.forward.engine as engine
    from torchdeblur.deconv import deblur_field

    monkeypatch.setattr(engine, "CHUNK_BYTES", 1)
    field = PSFField(sparse_kernels(1, 2, 2, 7, seed=9)[0], (30, 34))
    x = torch.rand(2, 3, 30, 34, generator=torch.Generator().manual_seed(10), dtype=torch.float64)
    kept = x.clone()
    deblur_field(x, field, method, **options)
    assert torch.equal(x, kept)


def test_regions_crop_kernels_to_their_support():
    kern = torch.zeros(1, 1, 31, 31, dtype=torch.float64)
    kern[0, 0, 15, 15:18] = 1 / 3  # reaches 2 px: k' = 5
    field = PSFField(kern, (40, 40))
    sizes = []
    deconvolve_regions(torch.rand(1, 1, 40, 40, dtype=torch.float64), field, lambda t, p: sizes.append(p.shape) or t)
    assert sizes == [torch.Size([1, 5, 5])]


def test_regions_pass_the_trusted_tiles_with_the_image_tiles():
    field = PSFField(sparse_kernels(2, 3, 4, 9, seed=3), (37, 53))
    g = torch.Generator().manual_seed(4)
    x = torch.rand(2, 3, 37, 53, generator=g, dtype=torch.float64)
    mask = (torch.rand(2, 1, 37, 53, generator=g) > 0.3).double()
    # each tile weighted by its own cut of the mask, blended by windows that sum to one: x . mask
    for max_bytes in (None, 1):
        out = deconvolve_regions(x, field, lambda t, p, m: t * m, trusted=mask, max_bytes=max_bytes)
        torch.testing.assert_close(out, x * mask, rtol=0, atol=1e-13)


@pytest.mark.parametrize("window,overlap", [("hat", 1.0), ("cosine", 0.5)])
def test_filtered_blocks_with_the_whole_image_as_context_are_the_windowed_filters(window, overlap):
    from functools import partial

    from torchdeblur.deconv.boundary import liu_jia_extension
    from torchdeblur.deconv.wiener_regions import _wiener_transfer
    from torchdeblur.deconv.wiener import wiener
    from torchdeblur.engine import filter_regions
    from torchdeblur.windows import partition_windows

    kern = sparse_kernels(1, 3, 4, 7, seed=11)[0]
    y = torch.rand(2, 3, 37, 52, generator=torch.Generator().manual_seed(12), dtype=torch.float64)
    field = PSFField(kern, (37, 52))
    # every block's tile is the whole image: x = sum_ij w_ij . wiener(y, k_ij), exactly
    out = filter_regions(y, field, partial(_wiener_transfer, weight=1e-2, reg="laplacian"),
                         lambda t, s: liu_jia_extension(t, s), margin=60, window=window, overlap=overlap)
    wr = partition_windows(37, 3, window=window, overlap=overlap).dense()
    wc = partition_windows(52, 4, window=window, overlap=overlap).dense()
    ref = sum(wr[i][:, None] * wc[j][None, :] * wiener(y, kern[i, j], 1e-2, border="liu_jia")
              for i in range(3) for j in range(4))
    torch.testing.assert_close(out, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("size,grid,k,margin", [((90, 120), (2, 2), 9, 20), ((90, 121), (3, 4), 7, 13),
                                                 ((64, 80), (2, 3), 11, 9)])
def test_filtered_blocks_are_each_blocks_tile_filtered(size, grid, k, margin):
    from functools import partial

    from torchdeblur.deconv.boundary import liu_jia_extension
    from torchdeblur.deconv.wiener_regions import _wiener_transfer
    from torchdeblur.deconv.wiener import wiener
    from torchdeblur.forward.regions import _filter_tiles, filter_regions

    kern = torch.rand(*grid, k, k, generator=torch.Generator().manual_seed(k), dtype=torch.float64)
    kern /= kern.sum((-2, -1), keepdim=True)
    y = torch.rand(1, 2, *size, generator=torch.Generator().manual_seed(15), dtype=torch.float64)
    field = PSFField(kern, size)
    out = filter_regions(y, field, partial(_wiener_transfer, weight=1e-2, reg="laplacian"),
                         lambda t, s: liu_jia_extension(t, s), margin=margin)
    # each block: its windows' Wiener filters of the block's own tile (block + margin, in the image)
    ref = torch.zeros_like(y)
    for rb, t0, t1 in _filter_tiles(size[0], grid[0], margin, "hat", 1.0, torch.float64, None):
        for cb, s0, s1 in _filter_tiles(size[1], grid[1], margin, "hat", 1.0, torch.float64, None):
            for a, i in zip(rb.weights, rb.cells):
                for b, j in zip(cb.weights, cb.cells):
                    x = wiener(y[..., t0:t1, s0:s1], kern[i, j], 1e-2, border="liu_jia")
                    ref[..., rb.start:rb.stop, cb.start:cb.stop] += (
                        a[:, None] * b[None, :] * x[..., rb.start - t0: rb.stop - t0, cb.start - s0: cb.stop - s0])
    torch.testing.assert_close(out, ref, rtol=0, atol=1e-12)


def test_wiener_field_filters_on_blocks_when_asked():
    from functools import partial

    from torchdeblur.deconv import wiener_field
    from torchdeblur.deconv.boundary import liu_jia_extension
    from torchdeblur.deconv.wiener_regions import _wiener_transfer, context_margin
    from torchdeblur.deconv.wiener import wiener
    from torchdeblur.engine import filter_regions

    kern = sparse_kernels(1, 2, 3, 7, seed=13)[0]
    y = torch.rand(1, 3, 60, 90, generator=torch.Generator().manual_seed(14), dtype=torch.float64)
    field = PSFField(kern, (60, 90))
    blocks = filter_regions(y, field, partial(_wiener_transfer, weight=1e-2, reg="laplacian"),
                            lambda t, s: liu_jia_extension(t, s))
    torch.testing.assert_close(wiener_field(y, field, 1e-2, blocks=True), blocks, rtol=0, atol=0)
    windows = deconvolve_regions(y, field, lambda t, p: wiener(t, p, 1e-2, border="liu_jia"),
                                 margin=context_margin(support_radius(kern)))
    torch.testing.assert_close(wiener_field(y, field, 1e-2), windows, rtol=0, atol=0)


def _gaussians(gh: int, gw: int, k: int, sigma: float) -> torch.Tensor:
    """``(gh, gw, k, k)`` Gaussian blobs, their width growing across the cells (no zeros in their OTFs)."""
    x = torch.arange(k, dtype=torch.float64) - k // 2
    widths = sigma * (1 + 0.1 * torch.arange(gh * gw, dtype=torch.float64)).reshape(gh, gw, 1, 1)
    blobs = torch.exp(-(x[:, None] ** 2 + x[None, :] ** 2) / (2 * widths**2))
    return blobs / blobs.sum((-2, -1), keepdim=True)


def _numpy_containment(psf: np.ndarray, weight: float, margin: int, n: int) -> float:
    # the Wiener-Hunt filter's impulse response on an n x n torus, from NumPy's FFT and the
    # Laplacian's stencil (not the library's transfer functions)
    k = psf.shape[0]
    pad = np.zeros((n, n))
    pad[:k, :k] = psf
    otf = np.fft.fft2(np.roll(pad, (-(k // 2), -(k // 2)), (0, 1)))
    lap = np.zeros((n, n))
    lap[0, 0], lap[0, 1], lap[1, 0], lap[0, -1], lap[-1, 0] = 4, -1, -1, -1, -1
    g = np.fft.ifft2(np.conj(otf) / (np.abs(otf) ** 2 + weight * np.abs(np.fft.fft2(lap)) ** 2)).real
    d = np.minimum(np.arange(n), n - np.arange(n)) <= margin
    return float((g[d][:, d] ** 2).sum() / (g**2).sum())


def test_filter_containment_is_the_share_of_the_filters_energy_near_its_centre():
    from torchdeblur._fft import fast_size
    from torchdeblur.deconv.spatial import filter_containment

    g = torch.Generator().manual_seed(21)
    streak = torch.zeros(31, 31, dtype=torch.float64)
    streak[15, :] = 1 / 31  # a 31 px horizontal streak: its OTF has zeros the weak prior barely fills
    psfs = torch.stack([streak, torch.rand(31, 31, generator=g, dtype=torch.float64) ** 8])
    psfs = psfs / psfs.sum((-2, -1), keepdim=True)
    for weight in (1e-4, 1e-2):
        got = filter_containment(psfs, weight, "laplacian", 40)
        assert got.shape == (2, 41)
        for i in range(2):
            for m in (0, 7, 25, 40):  # every radius on the same torus
                want = _numpy_containment(psfs[i].numpy(), weight, m, fast_size(161))
                assert got[i, m].item() == pytest.approx(want, abs=1e-10)
    assert bool((got.diff(dim=1) >= 0).all())
    # a smooth blob's filter stays close; a uniform streak's OTF has zeros and its filter rings far
    assert filter_containment(_gaussians(1, 1, 15, 1.5)[0], 1e-3, "laplacian", 16)[0, -1] > 0.9999
    assert filter_containment(streak[None], 1e-3, "laplacian", 40)[0, -1] < 0.75


def test_filter_saving_on_large_images_only_and_never_past_the_work_limit():
    assert filter_saving((460, 614), (3, 4), 18, 32, 9) < 0
    assert filter_saving((3024, 4032), (3, 4), 130, 256, 65) > 0
    # 24 x 32 cells of 63 px against 1000 px of context: the blocks would be solved on a coarser grid
    assert filter_saving((1512, 2016), (24, 32), 500, 1000, 251) == -math.inf


def test_wiener_tiling_takes_blocks_where_they_pay_and_the_filters_reach_fits(monkeypatch):
    from torchdeblur._fft import fast_size
    import torchdeblur.deconv.wiener_regions as spatial
    from torchdeblur.deconv.spatial import (BLOCK_CONTEXT, BLOCKS_CONTAINED, context_margin, filter_containment,
                                            probe_containment, wiener_tiling)
    from torchdeblur.engine import filter_margin

    short = _gaussians(3, 4, 15, 1.5).float()
    long = torch.zeros(3, 4, 41, 41)
    long[..., 20, :] = 1 / 41
    big = (3024, 4032)
    assert wiener_tiling(PSFField.from_kernels(short, (300, 400)), (300, 400)) == ("windows", context_margin(7))  # small: blocks cost more
    # a blob's filter keeps its share within a radius or two: the blocks get their least context
    assert wiener_tiling(PSFField.from_kernels(short, big), big) == ("blocks", BLOCK_CONTEXT * 7)
    # a 5 px box blurred across by a Gaussian reaches farther: the least radius that keeps the share
    x = torch.arange(41.0) - 20
    box = torch.exp(-x[:, None] ** 2 / 12.5) * ((x[:, None].abs() <= 6) & (x[None, :].abs() <= 2))
    box = PSFField.from_kernels((box / box.sum()).expand(3, 4, 41, 41), big)
    tiling, context = wiener_tiling(box, big)
    shares = probe_containment(box)
    assert tiling == "blocks" and BLOCK_CONTEXT * 6 < context < filter_margin(6)
    assert shares[context] >= BLOCKS_CONTAINED > shares[context - 1]
    # a given margin is the context of either tiling
    assert wiener_tiling(box, big, margin=40) == ("blocks", 40)
    assert wiener_tiling(box, big, margin=10) == ("windows", 10)
    # blocks would save more than twice the probes' work: the long streak's field is probed, and
    # its filter reaches past the blocks' widest context
    assert filter_saving(big, (3, 4), context_margin(20), filter_margin(20), 41) > 2 * 5 * fast_size(4 * 160 + 1) ** 2
    assert filter_containment(long[0, :1], 1e-3, "laplacian", 160)[0, -1] < BLOCKS_CONTAINED
    assert wiener_tiling(PSFField.from_kernels(long, big), big) == ("windows", context_margin(20))
    # any probed cell decides: one long streak in a corner keeps the window tiles
    mixed = torch.zeros(3, 4, 41, 41)
    mixed[..., 13:28, 13:28] = short
    mixed[2, 3] = long[0, 0]
    assert wiener_tiling(PSFField.from_kernels(mixed, big), big)[0] == "windows"
    # the most spread kernel (the streak) is probed first, and a probe below the share ends the probing
    probed = []
    monkeypatch.setattr(spatial, "filter_containment", lambda psfs, *a: probed.append(psfs) or filter_containment(psfs, *a))
    stopped = probe_containment(PSFField.from_kernels(mixed, big), stop_below=BLOCKS_CONTAINED)
    assert len(probed) == 1 and torch.equal(probed[0][0], long[0, 0])
    torch.testing.assert_close(stopped, filter_containment(long[0, :1], 1e-3, "laplacian", filter_margin(20))[0])
    assert torch.equal(probe_containment(box, stop_below=BLOCKS_CONTAINED), shares) and len(probed) == 6
    monkeypatch.undo()
    mixed[2, 3] = mixed[2, 2]
    assert wiener_tiling(PSFField.from_kernels(mixed, big), big)[0] == "blocks"
    # a batch of fields: every image's probes count
    batch = torch.stack([mixed, mixed.clone()])
    assert wiener_tiling(PSFField(batch, big), big)[0] == "blocks"
    batch[1, 0, 0] = long[0, 0]
    assert wiener_tiling(PSFField(batch, big), big)[0] == "windows"


def test_wiener_field_auto_runs_the_tiling_wiener_tiling_names():
    from torchdeblur.deconv import wiener_field
    from torchdeblur.deconv.spatial import wiener_tiling

    kern = _gaussians(3, 4, 9, 1.0).float()
    for size, tiling in (((90, 120), "windows"), ((1008, 1344), "blocks")):
        field = PSFField.from_kernels(kern, size)
        y = torch.rand(1, 1, *size, generator=torch.Generator().manual_seed(22))
        named, context = wiener_tiling(field, size)
        assert named == tiling
        named = wiener_field(y, field, blocks=True, margin=context) if tiling == "blocks" else wiener_field(y, field, blocks=False)
        assert torch.equal(wiener_field(y, field), named)
        assert not torch.equal(wiener_field(y, field, blocks=tiling != "blocks"), named)
    # the blocks' own default context (filter_margin) is not the one auto found
    assert not torch.equal(wiener_field(y, field, blocks=True), named)
    # the rule was measured with the default border: the others keep their window tiles
    assert torch.equal(wiener_field(y, field, border="reflect"), wiener_field(y, field, border="reflect", blocks=False))
    for bad in ("yes", 1):
        with pytest.raises(InputValueError, match="blocks"):
            wiener_field(y, field, blocks=bad)


def test_filtered_blocks_keep_an_unblurred_image():
    from torchdeblur.deconv import wiener_field

    delta = torch.zeros(2, 3, 9, 9, dtype=torch.float64)
    delta[..., 4, 4] = 1.0
    y = torch.rand(1, 3, 40, 50, dtype=torch.float64)
    torch.testing.assert_close(wiener_field(y, PSFField(delta, (40, 50)), blocks=True), y, rtol=0, atol=1e-12)


def test_a_dense_field_is_solved_per_region_on_a_coarser_grid_within_the_work_limit():
    from torchdeblur.deconv import deblur_field

    # 5 px cells against 24 px of context (k = 25): each tile is most of the image. Rows:
    # 12 cells cut 12 image lengths, 8 cut 8 (tiles clipped to the 60 rows); columns: 16 cells
    # cut 16 * 58 / 80 = 11.6 image lengths, 10 cut 10 * 64 / 80 = 8.0, 11 cut 8.7
    assert REGION_WORK_LIMIT == 8.0
    kernels = torch.rand(12, 16, 25, 25, generator=torch.Generator().manual_seed(3))
    field = PSFField.from_kernels(kernels / kernels.sum(dim=(-2, -1), keepdim=True), (60, 80))
    x = torch.rand(2, 3, 60, 80, generator=torch.Generator().manual_seed(4))
    solved = []

    def identity(tiles, psfs):
        solved.append(psfs.shape[0])
        return tiles

    with pytest.warns(TorchDeblurWarning, match="12x16 field's regions .* solved on 8x10 cells") as caught:
        out = deconvolve_regions(x, field, identity)
    assert caught[0].filename == __file__  # the warning points at the caller's line, not inside the library
    assert sum(solved) == 2 * 8 * 10
    assert torch.allclose(out, x, atol=1e-6)  # the coarse windows still sum to one
    # the blocks' driver too (its tiles are blocks plus 8 r of context)
    ones = lambda k, size: torch.ones(k.shape[0], size[1] // 2 + 1, size[0], dtype=torch.complex64)  # noqa: E731
    with pytest.warns(TorchDeblurWarning, match="12x16 field's regions .* solved on") as caught:
        out = filter_regions(x, field, ones, lambda t, size: t, padded=False)
    assert caught[0].filename == __file__
    with pytest.warns(TorchDeblurWarning, match="solved on") as caught:  # four frames deeper: deblur_field,
        deblur_field(x, field, "wiener")  # wiener_field, the per-region driver, region_grid
    assert caught[0].filename == __file__
    assert torch.allclose(out, x, atol=1e-5)


def test_a_coarse_cell_takes_the_fields_blend_of_kernels_at_its_centre():
    # 9 x 9 cells of 9 px: centres at 9 i + 4; the 3 x 3 coarse centres 27 a + 13 are the fine
    # centres 3 a + 1, where that fine window is 1 and the others 0; between centres, a blend
    kernels = torch.rand(2, 9, 9, 5, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    with pytest.warns(TorchDeblurWarning, match="solved on 3x3"):
        coarse = region_grid(kernels, (81, 81), lambda size, cells: cells * 8 / 3, 10, "hat", 1.0)
    assert coarse.shape == (2, 3, 3, 5, 5)
    assert torch.allclose(coarse, kernels[:, 1::3, 1::3], atol=1e-12)
    with pytest.warns(TorchDeblurWarning):
        two = region_grid(kernels, (81, 81), lambda size, cells: cells * 4, 10, "hat", 1.0)
    # 2 cells: centres at 19.75 and 60.25, rounded to 20 (7/9 of the way from fine centre 13 to 22)
    # and 60 (2/9 of the way from 58 to 67): bilinear blends of four kernels each
    near = {0: {1: 2 / 9, 2: 7 / 9}, 1: {6: 7 / 9, 7: 2 / 9}}
    for a in (0, 1):
        for b in (0, 1):
            blend = sum(wi * wj * kernels[:, i, j] for i, wi in near[a].items() for j, wj in near[b].items())
            assert torch.allclose(two[:, a, b], blend, atol=1e-12)
