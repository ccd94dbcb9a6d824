"""Residual plot of a pattern fit: per photo, each dot's residual as an arrow."""

from __future__ import annotations

from pathlib import Path

import numpy as np

MAX_PANELS = 6


def write_residual_plot(path: Path, fit, width: int, height: int, title: str) -> None:
    """PNG with one panel per photo (arrows: residual, model minus detection, scaled
    x50 px; colour: |residual| px) and a histogram of |residual| over all photos."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    photos = fit.photos[:MAX_PANELS]
    n = len(photos) + 1
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.2 * rows), squeeze=False)
    vmax = max(
        float(
            np.percentile(np.concatenate([np.linalg.norm(r, axis=1) for r in fit.residual_px]), 99)
        ),
        1e-3,
    )
    scale = 50.0
    for ax, ph, r in zip(axes.flat, photos, fit.residual_px):
        mag = np.linalg.norm(r, axis=1)
        q = ax.quiver(
            ph.pixels[:, 0],
            ph.pixels[:, 1],
            r[:, 0] * scale,
            r[:, 1] * scale,
            mag,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            cmap="viridis",
            clim=(0, vmax),
            width=0.003,
        )
        ax.set_xlim(-0.5, width - 0.5)
        ax.set_ylim(height - 0.5, -0.5)
        ax.set_aspect("equal")
        rms = fit.per_photo_px[ph.name]
        ax.set_title(f"{ph.name}: {len(ph.lattice_ids)} dots, {rms:.3f} px RMS", fontsize=9)
        fig.colorbar(q, ax=ax, label="|residual| px (arrows x50)")
    hist = axes.flat[len(photos)]
    allr = np.concatenate([np.linalg.norm(r, axis=1) for r in fit.residual_px])
    hist.hist(allr, bins=40, color="0.4")
    hist.set_xlabel("|residual| px")
    hist.set_ylabel("dots")
    hist.set_title(f"all photos: {fit.rms_px:.3f} px, {fit.rms_mrad:.3f} mrad RMS", fontsize=9)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
