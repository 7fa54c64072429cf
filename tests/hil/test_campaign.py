"""Monte Carlo campaigns on Dask: the sweep file's errors, the crossing of factors, and a
campaign interrupted and resumed without repeating a finished run."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from hil.campaign import campaign_rows, done_ids, load_sweep, run_id
from onboard.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _sweep(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


def test_factors_cross_into_runs_with_stable_ids(tmp_path: Path) -> None:
    sweep = load_sweep(
        _sweep(
            tmp_path,
            '[campaign]\nscenario = "paper-i-rod-short"\nseed = 4\n[factors]\n'
            'seed = { range = [0, 3] }\ncalibration = ["none", "stage"]\n'
            "radio_loss = { uniform = [0.0, 0.2], n = 2 }\n",
        )
    )
    runs = sweep.runs()
    assert len(runs) == 3 * 2 * 2
    assert {r["seed"] for r in runs} == {0, 1, 2}
    assert all(0.0 <= r["radio_loss"] <= 0.2 for r in runs)
    ids = [run_id(r, sweep) for r in runs]
    assert len(set(ids)) == len(ids)
    again = load_sweep(sweep.path)  # drawn factors come from the campaign's seed
    assert [run_id(r, again) for r in again.runs()] == ids


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[factors]\nseed = []\n", r"sweep.toml: field 'factors.seed': an empty list"),
        ("[factors]\nwind = [1]\n", r"field 'factors.wind': unknown factor; one of seed"),
        ('[factors]\ncalibration = ["maybe"]\n', r"field 'factors.calibration': 'maybe'.*none"),
        ("[factors]\nradio_loss = [0.9]\n", r"factors.radio_loss.*0\.\.0\.5"),
        ("[factors]\nseed = { range = [5, 2] }\n", r"factors.seed.*1 to 100000 values"),
        ('[factors]\nfault = ["gust:force=nope"]\n', r"field 'factors.fault'"),
        ('[campaign]\nscenario = "nope"\n[factors]\nseed = [0]\n', r"campaign.scenario"),
        ("[campaign]\nduration_s = 0.1\n[factors]\nseed = [0]\n", r"campaign.duration_s.*1, 3600"),
        ("[factors]\n", r"field 'factors': a table of at least one"),
        ('[factors]\nplant = ["gazebo"]\n', r"field 'factors.plant': 'gazebo'.*mujoco \| fmu"),
    ],
)
def test_a_bad_sweep_names_the_file_the_field_and_what_is_allowed(
    tmp_path: Path, text: str, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        load_sweep(_sweep(tmp_path, text))


def _campaign(sweep: Path, out: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "campaign", str(sweep), "--workers", "2",
         "--out", str(out), "--quiet"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip


def _interrupted_then_resumed(sweep: Path, out: Path, after: int, total: int) -> None:
    """Run a campaign, SIGTERM it once `after` runs are done, run it again to the end;
    assert that no run finished before the interruption was flown again."""
    first = _campaign(sweep, out)
    deadline = time.monotonic() + 240.0 * after
    while len(done_ids(out)) < after and first.poll() is None:  # interrupt it once
        assert time.monotonic() < deadline, f"{after} runs not finished in time"
        time.sleep(0.2)
    first.send_signal(signal.SIGTERM)  # as a job scheduler stops it (Ctrl-C: SIGINT, the same)
    _, err = first.communicate(timeout=300)
    finished_before = done_ids(out)
    assert first.returncode == 130, err.decode()
    assert after <= len(finished_before) < total, "the interruption came too late to test"
    assert b"run the same command again to resume" in err
    second = _campaign(sweep, out)
    _, err = second.communicate(timeout=3 * 3600)
    assert second.returncode == 0, err.decode()
    assert len(done_ids(out)) == total
    started = Counter(line.split()[0] for line in (out / "started.log").read_text().splitlines())
    for rid in finished_before:  # finished before the interruption: never flown again
        assert started[rid] == 1


def test_an_interrupted_campaign_resumes_without_repeating_a_finished_run(
    tmp_path: Path,
) -> None:
    sweep = _sweep(
        tmp_path,
        '[campaign]\nscenario = "paper-i-rod-short"\nduration_s = 2.0\n'
        "[factors]\nseed = { range = [0, 6] }\n",
    )
    out = tmp_path / "camp"
    _interrupted_then_resumed(sweep, out, 2, 6)
    rows = campaign_rows(out)
    assert sorted(r["factor_seed"] for r in rows) == list(range(6))
    assert all(r["outcome"] == "completed" for r in rows)
    assert (out / "campaign.parquet").exists() and (out / "plots" / "seed.png").exists()
    assert "| 5 | 1 |" in (out / "summary.md").read_text()
    assert (out / "campaign.parquet").stat().st_size > 0


def test_one_campaign_a_directory(tmp_path: Path) -> None:
    import fcntl

    from hil.campaign import run_campaign

    sweep = load_sweep(_sweep(tmp_path, "[factors]\nseed = [0]\n"))
    out = tmp_path / "camp"
    out.mkdir()
    with (out / ".lock").open("w") as held:  # a campaign running there
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ConfigError, match="another campaign is running"):
            run_campaign(sweep, out, workers=1, progress=False)
    assert not (out / "started.log").exists()  # nothing flown


@pytest.mark.slow
def test_a_100_run_lab_campaign_succeeds_at_least_95_percent(tmp_path: Path) -> None:
    """The issue's campaign: interrupted once (after 20 runs), resumed, no finished run
    flown again, and at least 95 of the 100 lab draws within every paper threshold."""
    out = tmp_path / "lab-100"
    _interrupted_then_resumed(ROOT / "hil" / "campaigns" / "lab-100.toml", out, 20, 100)
    rows = campaign_rows(out)
    assert len(rows) == 100
    assert sum(r["success"] for r in rows) >= 95
