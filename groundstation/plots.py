"""PNG plots of the envelope (Fig. 4) and of a planner dry run."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from groundstation.dryrun import VehicleTrace


def plot_envelope(rows: Sequence[dict[str, float]], out: Path, title: str) -> None:
    """Allowable payload against the end-effector offset, and the arm's share."""
    x = [r["x_m"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    ax.plot(
        x, [r["allowable_kg"] for r in rows], "b-", lw=2, label="allowable payload (20 % margin)"
    )
    ax.plot(x, [r["max_kg"] for r in rows], "b:", label="m_max of (34), no margin")
    ax.plot(x, [r["virtual_kg"] for r in rows], "r--", label="arm's virtual payload (35)")
    ax.plot(x, [r["net_kg"] for r in rows], "g-", label="allowable less the arm's share")
    ax.set_xlabel("end-effector offset x_b^c (m)")
    ax.set_ylabel("payload (kg)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def plot_dry_run(traces: Sequence[VehicleTrace], hover_s: float, out: Path, title: str) -> None:
    """Per vehicle: x_e against x-bar_e, z_e against z-bar_e, activations, end-effector error."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), dpi=110, sharex=True)
    for i, tr in enumerate(traces):
        c = f"C{i}"
        axes[0].plot(tr.t_s, tr.x_e_m, c, label=f"x_e vehicle {i}")
        axes[0].plot(tr.t_s, [min(x, 0.5) for x in tr.x_bar_m], c, ls="--", label=f"x-bar_e {i}")
        axes[1].plot(tr.t_s, tr.z_e_m, c, label=f"z_e vehicle {i}")
        axes[1].plot(tr.t_s, tr.z_bar_m, c, ls="--", label=f"z-bar_e {i}")
        axes[2].plot(tr.t_s, tr.h_x, c, label=f"h1 (x) {i}")
        axes[2].plot(tr.t_s, tr.h_z, c, ls=":", label=f"h2 (z) {i}")
        axes[3].plot(tr.t_s, [1000 * e for e in tr.ee_error_m], c, label=f"vehicle {i}")
    labels = ["x in body (m)", "z in body (m)", "activation", "end-effector error (mm)"]
    for ax, label in zip(axes, labels, strict=True):
        ax.axvline(hover_s, color="k", lw=0.8, alpha=0.5)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1].set_xlabel("time (s); hover until the vertical line, then eq. (45)")
    axes[0].set_title(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
