"""hil CLI: the dependency check finds every plant library."""

from __future__ import annotations

import pytest

from hil.cli import PLANT_MODULES, main


def test_check_finds_the_plant_libraries(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check"]) == 0
    out = capsys.readouterr().out
    for name in PLANT_MODULES:
        assert name in out
    assert "missing" not in out
