"""Figures: a PSF field's paths over the image and its kernel grid (the thesis' Figures 10-12)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import torch


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Lay out ``fig``, write it to ``path`` (its folder made), close it; returns ``Path(path)``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def kernel_mosaic(kernels: torch.Tensor, gap: int = 1) -> np.ndarray:
    """Tile ``(gh, gw, k, k)`` kernels into one ``(gh (k + gap) - gap, gw (k + gap) - gap)`` array.

    Each kernel is scaled to its own maximum so that faint long paths stay visible; gaps are NaN.
    """
    k = kernels.detach().double().cpu()
    gh, gw, ks, _ = k.shape
    peak = k.amax(dim=(-2, -1), keepdim=True).clamp_min(torch.finfo(torch.float64).tiny)
    k = (k / peak).numpy()
    out = np.full((gh * (ks + gap) - gap, gw * (ks + gap) - gap), np.nan)
    for i in range(gh):
        for j in range(gw):
            out[i * (ks + gap) : i * (ks + gap) + ks, j * (ks + gap) : j * (ks + gap) + ks] = k[i, j]
    return out


def plot_field(field, image: Optional[torch.Tensor] = None, path: Optional[str] = None, title: Optional[str] = None):
    """Draw a :class:`~torchdeblur.field.PSFField`: paths coloured by time, and its kernels.

    Paths are drawn from each cell centre, magnified so that the longest reaches about 40 % of a
    cell (the factor is printed in the axis title). A batched field draws its first item.

    Args:
        field: the field.
        image: optional ``(C, H, W)`` or ``(H, W)`` tensor in [0, 1] drawn under the paths.
        path: file to save to (any format matplotlib knows); the figure is returned either way.
        title: figure title.

    Returns:
        matplotlib ``Figure``.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    kernels = field.kernels[0] if field.batched else field.kernels
    h, w = field.image_size
    gh, gw = field.grid
    fig, (ax_paths, ax_k) = plt.subplots(1, 2, figsize=(12, 4.8), gridspec_kw={"width_ratios": [w / h, gw / gh]})
    if image is not None:
        img = image.detach().float().cpu()
        img = img.permute(1, 2, 0).squeeze(-1) if img.ndim == 3 else img
        ax_paths.imshow(img.clamp(0, 1).numpy(), cmap="gray", extent=(-0.5, w - 0.5, h - 0.5, -0.5), alpha=0.6)
    centres = field.centres().cpu().numpy()
    if field.paths is not None:
        paths = field.paths.cpu().numpy()
        longest = float(np.linalg.norm(paths, axis=-1).max())
        scale = 0.4 * min(w / gw, h / gh) / longest if longest > 0 else 1.0
        tnorm = (field.times - field.times[..., :1]).cpu().numpy()
        span = float(tnorm.max()) or 1.0
        for i in range(gh):
            for j in range(gw):
                pts = centres[i, j] + scale * paths[i, j]
                segs = np.stack([pts[:-1], pts[1:]], axis=1)
                lc = LineCollection(segs, cmap="viridis", linewidths=2)
                lc.set_array(tnorm[i, j, :-1] / span)
                lc.set_clim(0, 1)
                ax_paths.add_collection(lc)
        ax_paths.set_title(f"paths of the cell centres (x{scale:.3g}), colour = time")
        fig.colorbar(lc, ax=ax_paths, fraction=0.046, label="time in exposure (fraction)")
    else:
        ax_paths.set_title("cell centres (kernels given, no paths)")
    ax_paths.plot(centres[..., 0].ravel(), centres[..., 1].ravel(), "r+", ms=6)
    ax_paths.set_xlim(-0.5, w - 0.5)
    ax_paths.set_ylim(h - 0.5, -0.5)
    ax_paths.set_aspect("equal")
    ax_paths.set_xlabel("u (column, px)")
    ax_paths.set_ylabel("v (row, px)")
    ax_k.imshow(kernel_mosaic(kernels), cmap="magma", interpolation="nearest")
    ax_k.set_title(f"{gh}x{gw} kernels, {field.kernel_size}x{field.kernel_size} px (each scaled to its max)")
    ax_k.set_xticks([])
    ax_k.set_yticks([])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
