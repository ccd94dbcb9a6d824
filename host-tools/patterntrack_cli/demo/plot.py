"""The plot of a run (out/demo/demo.png): estimated against true trajectories, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .scene import device_name


def plot(result: dict, seed: int, n: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs = sorted(result["pairs"].items())
    fig, axes = plt.subplots(1, 4, figsize=(20, 5), constrained_layout=True)
    ax_xy, ax_z, ax_e, ax_a = axes
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    worst_ang = 0.0  # radians
    for k, ((m, p), pr) in enumerate(pairs):
        if not pr.times:
            continue
        col = colors[k % len(colors)]
        t = np.array(pr.times)
        est = np.array(pr.est)
        true = np.array(pr.true)
        lab = f"{device_name(m)} sees {device_name(p)}"
        ax_xy.plot(true[:, 0], true[:, 2], "-", color=col, lw=2, alpha=0.4, label=f"{lab}: truth")
        ax_xy.plot(est[:, 0], est[:, 2], ".", color=col, ms=2, label=f"{lab}: estimate")
        ax_z.plot(t, true[:, 1], "-", color=col, lw=2, alpha=0.4)
        ax_z.plot(t, est[:, 1], ".", color=col, ms=2)
        pos_err, ang_err = pr.errors()
        ax_e.plot(t, pos_err * 100, ".", color=col, ms=3, label=lab)
        ax_a.plot(t, np.degrees(ang_err), ".", color=col, ms=3)
        worst_ang = max(worst_ang, float(np.nanmax(ang_err, initial=0.0)))
    ax_xy.set_xlabel("x in the module's camera frame (m)")
    ax_xy.set_ylabel("z (forward) (m)")
    ax_xy.set_title("peer projector position: estimate (dots) vs truth (line)")
    if len(pairs) <= 6:
        ax_xy.legend(fontsize=7)
    ax_z.set_xlabel("time (s)")
    ax_z.set_ylabel("y (down) in the module's camera frame (m)")
    ax_z.set_title("y over time")
    ax_e.set_xlabel("time (s)")
    ax_e.set_ylabel("position error (cm)")
    ax_e.set_title("position error over time")
    ax_a.set_xlabel("time (s)")
    ax_a.set_ylabel("angular error (deg)")
    # Linear while every error is small; symlog keeps a 180-degree twin and 0.05 deg readable.
    if worst_ang > np.radians(5.0):
        ax_a.set_yscale("symlog", linthresh=1.0)
    else:
        ax_a.set_ylim(bottom=0.0)
    ax_a.set_title("angular error over time")
    if len(pairs) <= 6:
        ax_e.legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"PatternTrack demo (simulator): {n} phones on a table, seed {seed}")
    fig.savefig(path, dpi=110)
    plt.close(fig)
