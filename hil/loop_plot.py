"""The real-time run's loop figure: each daemon's period-error and work-time
histograms (log counts), with the period and the 200 us target marked."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

TARGET_US = 200.0


def plot_loops(loop_files: list[Path], out: Path) -> Path | None:
    """loop_jitter.png from the daemons' loop.json files (None when there are none)."""
    data = [json.loads(p.read_text()) for p in loop_files if p.exists()]
    if not data:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110)
    for i, d in enumerate(data):
        h = d.get("histograms", {})
        label = f"vehicle {d.get('system_id', i + 1)}"
        for ax, key in zip(axes, ("period_error_us", "work_us"), strict=True):
            bins = h.get(key, [])
            if bins:
                x, n = zip(*bins, strict=True)
                ax.plot(x, n, ".", ms=3, label=label, color=f"C{i}")
    loop = data[0].get("loop", {})
    axes[0].axvline(TARGET_US, color="k", ls="--", lw=0.8, label="target p99 200 us")
    axes[1].axvline(loop.get("period_us", 1000.0), color="r", ls="--", lw=0.8, label="period")
    axes[0].set_xlabel("|period - nominal| (us)")
    axes[1].set_xlabel("step work (us)")
    for ax in axes:
        ax.set_yscale("log")
        ax.set_xscale("symlog", linthresh=10.0)
        ax.set_xlim(left=0.0)
        ax.set_ylabel("steps")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("daemon loop period error")
    axes[1].set_title("daemon step work")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
