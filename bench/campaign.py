"""The campaign's throughput: runs per minute of hil/campaigns/demo.toml's four lab runs
(12 s each, half of them with a calibration hover first) on a local Dask cluster of 1
and of 2 workers, cluster start-up included, each into a fresh directory."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hil.campaign import load_sweep, run_campaign

SWEEP = Path(__file__).resolve().parents[1] / "hil" / "campaigns" / "demo.toml"


def throughput(workers: tuple[int, ...] = (1, 2)) -> dict[str, Any]:
    """Runs per minute at each worker count (one campaign each)."""
    sweep = load_sweep(SWEEP)
    out: dict[str, Any] = {"sweep": SWEEP.name, "runs": len(sweep.runs())}
    for n in workers:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            done, total = run_campaign(sweep, Path(tmp), workers=n, progress=False)
            wall = time.perf_counter() - t0
        assert done == total
        out[f"workers_{n}"] = {"wall_s": round(wall, 1), "runs_per_min": round(60 * done / wall, 2)}
    return out


def report() -> dict[str, Any]:
    """throughput(), printed as `make bench` prints its figures."""
    print("hil campaign demo.toml (4 runs) on 1, then 2 Dask workers: ...", file=sys.stderr)
    tp = throughput()
    print(
        f"{'campaign_runs_per_min':26s} 1 worker {tp['workers_1']['runs_per_min']:.2f}, "
        f"2 workers {tp['workers_2']['runs_per_min']:.2f} ({tp['runs']} runs, start-up in)"
    )
    return tp
