"""Monte Carlo campaigns on dask.distributed: a sweep file's factors crossed into runs,
each run a lockstep bench run on a worker, one Parquet row per run with every factor
and every scalar metric.

A campaign directory holds `runs/RUN_ID.parquet` (written by the worker that ran it,
atomically: a temporary name, then a rename), `started.log` (one line per run begun),
and, at the end, `campaign.parquet` (every row), `summary.md` and `plots/`. A run whose
file exists is done: running the same sweep into the same directory again resumes it
and repeats no finished run. RUN_ID is a hash of the run's factors.

Sweep file (see hil/campaigns/):

    [campaign]
    scenario = "paper-i-rod-lab-short"   # the default for every run
    duration_s = 24.0                    # optional: cut every run
    seed = 0                             # the campaign's own, for drawn factors

    [factors]                            # each a list, a range or a distribution
    seed = { range = [0, 100] }          # ints 0..99
    calibration = ["none", "stage"]
    thrust_coefficient_bias_pct = [-5.0, 0.0, 5.0]
    radio_loss = { uniform = [0.0, 0.2], n = 4 }
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from onboard.config import read_toml
from onboard.errors import ConfigError

__all__ = [
    "FACTORS",
    "Sweep",
    "campaign_rows",
    "load_sweep",
    "run_campaign",
    "run_one",
    "summarise",
]

RUNS_DIR = "runs"
STARTED_LOG = "started.log"

# factor name -> what it sets (the allowed values are checked in _check_value)
FACTORS = {
    "seed": "RunOptions.seed: every random stream of the run (draws, noise, loss)",
    "scenario": "the scenario's name (`hil scenarios`)",
    "calibration": "none | stage: fly uncalibrated, or an unloaded calibration hover first",
    "mismatch": "none | lab: the plants' tolerances",
    "sensors": "ideal | lab | lab-fc-truth | lab-imu: the emulators' sensing",
    "thrust_coefficient_bias_pct": "every vehicle's k_f off by this many % (-50..50)",
    "radio_loss": "the radio's packet loss, 0..0.5 (both ways)",
    "fault": "a --fault spec (hil faults), or '' for none",
    "consensus": "true | false",
    "plant": "mujoco | fmu",
}
THRESHOLDS = {  # the paper's, as tests/hil/test_scenarios.py holds them
    "mass_error_pct": 5.0,
    "consensus_spread_pct": 1.0,
    "track_rms_pos_m": 0.05,
    "track_rms_att_deg": 3.0,
    "envelope_violation_m": 0.005,
}


@dataclass(frozen=True)
class Sweep:
    """A sweep file, resolved: the defaults and the factors' values."""

    path: Path
    scenario: str
    duration_s: float | None
    factors: dict[str, list[Any]]

    def runs(self) -> list[dict[str, Any]]:
        """Every combination of the factors' values, in a fixed order."""
        names = list(self.factors)
        return [dict(zip(names, values, strict=True)) for values in product(*self.factors.values())]


def _problem(path: Path, field: str, what: str) -> ConfigError:
    return ConfigError(f"{path}: field '{field}': {what}")


def _values(path: Path, name: str, spec: Any, rng: np.random.Generator) -> list[Any]:
    """A factor's values: a list, {range = [a, b]} (ints a..b-1) or {uniform = [lo, hi],
    n = N} (drawn from the campaign's seed)."""
    field = f"factors.{name}"
    if isinstance(spec, list):
        if not spec:
            raise _problem(path, field, "an empty list")
        return spec
    if isinstance(spec, dict) and set(spec) == {"range"}:
        r = spec["range"]
        if not (isinstance(r, list) and len(r) == 2 and all(isinstance(x, int) for x in r)):
            raise _problem(path, field, "range must be two integers [first, end)")
        if not r[0] < r[1] or r[1] - r[0] > 100_000:
            raise _problem(path, field, f"range {r} must hold 1 to 100000 values")
        return list(range(r[0], r[1]))
    if isinstance(spec, dict) and set(spec) == {"uniform", "n"}:
        u, n = spec["uniform"], spec["n"]
        if not (isinstance(u, list) and len(u) == 2 and all(isinstance(x, int | float) for x in u)):
            raise _problem(path, field, "uniform must be two numbers [lo, hi]")
        if not (isinstance(n, int) and 1 <= n <= 100_000) or not u[0] <= u[1]:
            raise _problem(path, field, "n must be in [1, 100000] and lo <= hi")
        return [float(x) for x in rng.uniform(u[0], u[1], n)]
    raise _problem(path, field, "must be a list, {range = [a, b]} or {uniform = [lo, hi], n = N}")


def _check_value(path: Path, name: str, value: Any) -> None:
    """ConfigError naming the file, the field and what is allowed."""
    from hil.scenarios import SCENARIOS
    from hil.sensors import SENSOR_PROFILES

    field = f"factors.{name}"
    allowed: dict[str, Callable[[Any], bool]] = {
        "seed": lambda v: isinstance(v, int) and 0 <= v <= 2**32 - 1,
        "scenario": lambda v: v in SCENARIOS,
        "calibration": lambda v: v in ("none", "stage"),
        "mismatch": lambda v: v in ("none", "lab"),
        "sensors": lambda v: v in SENSOR_PROFILES,
        "thrust_coefficient_bias_pct": lambda v: _number(v) and -50.0 <= v <= 50.0,
        "radio_loss": lambda v: _number(v) and 0.0 <= v <= 0.5,
        "fault": lambda v: isinstance(v, str),
        "consensus": lambda v: isinstance(v, bool),
        "plant": lambda v: v in ("mujoco", "fmu"),
    }
    if not allowed[name](value):
        raise _problem(path, field, f"{value!r} is not allowed: {FACTORS[name]}")
    if name == "fault" and value:
        from hil.faults import parse_fault

        try:
            parse_fault(value)
        except ConfigError as exc:
            raise _problem(path, field, str(exc)) from None


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _campaign_table(path: Path, camp: Any) -> tuple[str, float | None, int]:
    """[campaign]: the scenario, the runs' duration (None: the scenario's) and the seed."""
    from hil.scenarios import SCENARIOS

    if not isinstance(camp, dict):
        raise _problem(path, "campaign", "must be a table")
    extra = set(camp) - {"scenario", "duration_s", "seed"}
    if extra:
        raise _problem(path, f"campaign.{sorted(extra)[0]}", "unknown (scenario, duration_s, seed)")
    scenario = camp.get("scenario", "paper-i-rod-short")
    if scenario not in SCENARIOS:
        raise _problem(path, "campaign.scenario", f"{scenario!r}: one of {', '.join(SCENARIOS)}")
    duration = camp.get("duration_s")
    if duration is not None and not (_number(duration) and 1.0 <= duration <= 3600.0):
        raise _problem(path, "campaign.duration_s", f"must be in [1, 3600] s, got {duration!r}")
    seed = camp.get("seed", 0)
    if not (isinstance(seed, int) and 0 <= seed <= 2**32 - 1):
        raise _problem(path, "campaign.seed", "must be an integer in [0, 4294967295]")
    return scenario, None if duration is None else float(duration), seed


def load_sweep(path: Path) -> Sweep:
    """A sweep TOML (ConfigError: the file, the field, what is allowed)."""

    data = read_toml(path)
    unknown = set(data) - {"campaign", "factors"}
    if unknown:
        raise ConfigError(f"{path}: unknown table {sorted(unknown)[0]!r} ([campaign], [factors])")
    scenario, duration, seed = _campaign_table(path, data.get("campaign", {}))
    raw = data.get("factors", {})
    if not isinstance(raw, dict) or not raw:
        raise _problem(path, "factors", f"a table of at least one of: {', '.join(FACTORS)}")
    rng = np.random.default_rng(seed)
    factors: dict[str, list[Any]] = {}
    for name, spec in raw.items():
        if name not in FACTORS:
            raise _problem(path, f"factors.{name}", f"unknown factor; one of {', '.join(FACTORS)}")
        factors[name] = _values(path, name, spec, rng)
        for v in factors[name]:
            _check_value(path, name, v)
    sweep = Sweep(path, scenario, duration, factors)
    if len(sweep.runs()) > 100_000:
        raise _problem(path, "factors", f"{len(sweep.runs())} runs: at most 100000")
    return sweep


def run_id(run: dict[str, Any], sweep: Sweep) -> str:
    """A run's name: a hash of its factors and the sweep's defaults."""
    key = json.dumps({"run": run, "scenario": sweep.scenario, "duration_s": sweep.duration_s},
                     sort_keys=True)  # fmt: skip
    return hashlib.sha1(key.encode()).hexdigest()[:16]


def _flat(metrics: dict[str, Any]) -> dict[str, Any]:
    """The scalar metrics (a per-vehicle list: its max and mean)."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        if isinstance(v, bool | int | float | str):
            out[k] = v
        elif isinstance(v, list) and v and all(_number(x) for x in v):
            out[f"{k}_max"], out[f"{k}_mean"] = float(max(v)), float(np.mean(v))
    return out


def success(m: dict[str, Any]) -> bool:
    """Completed and within every paper threshold."""
    if m.get("outcome") != "completed":
        return False
    return all(_number(m.get(k)) and m[k] <= lim for k, lim in THRESHOLDS.items())


def run_one(run: dict[str, Any], sweep: Sweep, out_dir: Path) -> dict[str, Any]:
    """Fly one run (on a worker) and write its row; the row."""
    from hil.faults import parse_fault
    from hil.mismatch import LAB, NOMINAL
    from hil.plant_side import RunOptions
    from hil.run import run_scenario
    from hil.scenarios import get_scenario
    from hil.sensors import SENSOR_PROFILES

    rid = run_id(run, sweep)
    with (out_dir / STARTED_LOG).open("a") as f:  # one short append: atomic
        f.write(f"{rid} {os.getpid()}\n")
    sc = get_scenario(run.get("scenario", sweep.scenario))
    if "calibration" in run:
        sc = replace(sc, calibration=run["calibration"])
    if "radio_loss" in run:
        imp = sc.impairments
        sc = replace(sc, impairments=replace(imp, radio=replace(imp.radio, loss=run["radio_loss"])))
    tol = {"none": NOMINAL, "lab": LAB}[run["mismatch"]] if "mismatch" in run else sc.mismatch
    if "thrust_coefficient_bias_pct" in run:
        tol = replace(tol, thrust_coefficient_bias=run["thrust_coefficient_bias_pct"] / 100.0)
    options = RunOptions(
        seed=run.get("seed", 0),
        consensus=run.get("consensus", True),
        plant=run.get("plant", "mujoco"),
        duration_s=sweep.duration_s,
        faults=(parse_fault(run["fault"]),) if run.get("fault") else (),
        mismatch=tol,
        sensors=SENSOR_PROFILES[run["sensors"]] if "sensors" in run else None,
    )
    t0 = time.perf_counter()
    try:
        m = run_scenario(sc, options, None, write_log=False).metrics
        error = ""
    except Exception as exc:
        m, error = {"outcome": f"error: {type(exc).__name__}: {exc}"}, str(exc)
    row = {
        "run_id": rid,
        **{f"factor_{k}": v for k, v in run.items()},
        **_flat(m),
        "success": success(m),
        "error": error,
        "run_wall_s": time.perf_counter() - t0,
    }
    _write_row(row, out_dir / RUNS_DIR / f"{rid}.parquet")
    return row


def _write_row(row: dict[str, Any], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    pq.write_table(pa.Table.from_pylist([row]), tmp)
    tmp.replace(path)  # atomic: a file under its name is a finished run


def done_ids(out_dir: Path) -> set[str]:
    """The runs already finished in a campaign directory."""
    return {p.stem for p in (out_dir / RUNS_DIR).glob("*.parquet")}


def campaign_rows(out_dir: Path) -> list[dict[str, Any]]:
    """Every finished run's row."""
    import pyarrow.parquet as pq

    rows: list[dict[str, Any]] = []
    for p in sorted((out_dir / RUNS_DIR).glob("*.parquet")):
        rows += pq.read_table(p).to_pylist()
    return rows


def run_campaign(
    sweep: Sweep,
    out_dir: Path,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    max_runs: int | None = None,
) -> tuple[int, int]:
    """Run what is not yet done on Dask; (runs done now, runs in the sweep). max_runs:
    stop after this many (a test's interruption)."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    out_dir.mkdir(parents=True, exist_ok=True)
    lock = _lock(out_dir)  # one campaign a directory: two would both fly a run
    runs = sweep.runs()
    done = done_ids(out_dir)
    todo = [r for r in runs if run_id(r, sweep) not in done]
    if max_runs is not None:
        todo = todo[:max_runs]
    if not todo:
        summarise(out_dir, list(sweep.factors))
        lock.close()
        return 0, len(runs)
    if scheduler:
        client = Client(scheduler)
        cluster = None
    else:
        cluster = LocalCluster(  # on loopback, no dashboard
            n_workers=workers, threads_per_worker=1, processes=True, memory_limit=0,
            host="127.0.0.1", dashboard_address=None,
        )  # fmt: skip
        client = Client(cluster)
    bar = tqdm(total=len(runs), initial=len(runs) - len(todo), unit="run", disable=not progress)
    finished = 0
    try:
        futures = [client.submit(run_one, r, sweep, out_dir, pure=False) for r in todo]
        for fut in as_completed(futures):
            row = fut.result()
            finished += 1
            bar.set_postfix_str(f"{row['run_id'][:6]} {'ok' if row['success'] else 'FAIL'}")
            bar.update(1)
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
        lock.close()
    summarise(out_dir, list(sweep.factors))
    return finished, len(runs)


def _lock(out_dir: Path) -> Any:
    """DIR/.lock, held exclusively while a campaign runs (ConfigError: another holds it)."""
    import fcntl

    f = (out_dir / ".lock").open("w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise ConfigError(
            f"{out_dir}: another campaign is running in this directory (wait for it, "
            "or stop it: Ctrl-C or SIGTERM, then run again to resume)"
        ) from None
    return f


def _groups(
    rows: Sequence[dict[str, Any]], factor: str
) -> Iterator[tuple[Any, list[dict[str, Any]]]]:
    key = f"factor_{factor}"
    values = sorted({r.get(key) for r in rows}, key=lambda v: (str(type(v)), v))
    for v in values:
        yield v, [r for r in rows if r.get(key) == v]


def summarise(out_dir: Path, factors: list[str]) -> Path:
    """campaign.parquet, summary.md (success rate and mass error by factor value) and a
    plot per factor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = campaign_rows(out_dir)
    if rows:
        pq.write_table(pa.Table.from_pylist(rows), out_dir / "campaign.parquet")
    n_ok = sum(bool(r["success"]) for r in rows)
    lines = [
        f"# Campaign: {len(rows)} runs, {n_ok} successful ({_pct(n_ok, len(rows))})",
        "",
        "success: completed and within every paper threshold "
        + ", ".join(f"{k} <= {v:g}" for k, v in THRESHOLDS.items()),
    ]
    plots = out_dir / "plots"
    plots.mkdir(exist_ok=True)
    for factor in factors:
        lines += ["", f"## {factor}", "", "| value | runs | success | mass error median | max |"]
        lines += ["| --- | --- | --- | --- | --- |"]
        xs, rates, errs = [], [], []
        for v, group in _groups(rows, factor):
            e = [r["mass_error_pct"] for r in group if _number(r.get("mass_error_pct"))]
            ok = sum(bool(r["success"]) for r in group)
            med = f"{np.median(e):.2f} %" if e else "-"
            mx = f"{max(e):.2f} %" if e else "-"
            lines.append(f"| {v} | {len(group)} | {_pct(ok, len(group))} | {med} | {mx} |")
            xs.append(str(v))
            rates.append(100.0 * ok / len(group))
            errs.append(float(np.median(e)) if e else math.nan)
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
        a1.bar(xs, rates, color="tab:green")
        a1.set_ylim(0, 105)
        a1.set_ylabel("success rate (%)")
        a2.plot(xs, errs, "o-")
        a2.axhline(THRESHOLDS["mass_error_pct"], color="tab:red", ls="--", label="5 % target")
        a2.set_ylabel("mass error, median (%)")
        a2.legend()
        for a in (a1, a2):
            a.set_xlabel(factor)
            a.tick_params(axis="x", labelrotation=30)
        fig.tight_layout()
        fig.savefig(plots / f"{factor}.png", dpi=110)
        plt.close(fig)
    varied = [f for f in factors if len({r.get(f"factor_{f}") for r in rows}) > 1]
    if len(varied) >= 2:
        lines += _cross_table(rows, varied[0], varied[1])
    path = out_dir / "summary.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _cross_table(rows: Sequence[dict[str, Any]], a: str, b: str) -> list[str]:
    """The median mass error (and successes / runs) of every pair of a's and b's values."""
    b_values = [v for v, _ in _groups(rows, b)]
    lines = ["", f"## mass error: {a} against {b}", ""]
    lines.append(f"| {a} | " + " | ".join(f"{b} = {v}" for v in b_values) + " |")
    lines.append("| --- |" + " --- |" * len(b_values))
    for va, group in _groups(rows, a):
        cells = []
        for _, cell in _groups(group, b):
            e = [r["mass_error_pct"] for r in cell if _number(r.get("mass_error_pct"))]
            ok = sum(bool(r["success"]) for r in cell)
            cells.append(f"{np.median(e):.2f} % ({ok}/{len(cell)})" if e else f"- (0/{len(cell)})")
        lines.append(f"| {va} | " + " | ".join(cells) + " |")
    return lines


def _pct(k: int, n: int) -> str:
    return f"{100.0 * k / n:.1f} %" if n else "-"
