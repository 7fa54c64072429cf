"""`hil run --video`: the MuJoCo plant rendered offscreen into a GIF or an MP4."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from hil.plant_side import RunOptions
from hil.run import run_scenario, without_wall_clock
from hil.scenarios import get_scenario

SHORT = RunOptions(seed=0, duration_s=1.2)


def test_a_gif_of_the_run_moves_and_the_run_is_the_same_without_it(tmp_path: Path) -> None:
    sc = get_scenario("ring-6-short")
    gif = tmp_path / "run.gif"
    with_video = run_scenario(sc, SHORT, None, write_log=False, video=gif).metrics
    without = run_scenario(sc, SHORT, None, write_log=False).metrics
    assert without_wall_clock(with_video) == without_wall_clock(without)  # it only reads
    im = Image.open(gif)
    n = int(getattr(im, "n_frames", 1))
    assert n >= 25  # 25 a simulated second
    frames = []
    for k in (0, n - 1):
        im.seek(k)
        frames.append(np.asarray(im.convert("L"), dtype=float))
    assert frames[0].std() > 5.0  # not blank: the fleet is in view
    assert np.abs(frames[1] - frames[0]).mean() > 1.0  # the frames differ over time


def test_an_mp4_of_the_run(tmp_path: Path) -> None:
    import imageio_ffmpeg

    mp4 = tmp_path / "run.mp4"
    run_scenario(get_scenario("paper-i-rod-short"), SHORT, None, write_log=False, video=mp4)
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    frames = [np.frombuffer(f, dtype=np.uint8) for f in reader]
    assert meta["size"] == (480, 360) and len(frames) >= 25
    assert np.abs(frames[-1].astype(float) - frames[0]).mean() > 1.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--video", "x.avi"], "write a .mp4 or a .gif"),
        (["--video", "x.gif", "--plant", "fmu"], "renders a lockstep run of the mujoco plant"),
        (["--video", "x.gif", "--realtime"], "renders a lockstep run of the mujoco plant"),
    ],
)
def test_bad_video_options_are_refused(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from hil.cli import main

    assert main(["run", "--out", str(tmp_path / "o"), *argv]) == 2
    assert message in capsys.readouterr().err
