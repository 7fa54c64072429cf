"""The Makefile's venv: made from /usr/bin/python3 where it is 3.11 or newer, else from
python3 on the PATH, and made again when it was made from another interpreter (checked
with `make -n` in a scratch copy: nothing is built)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STAMP = ".venv/.installed-stamp"
# what `make test` would hand down to this make (its variables and flags)
_FROM_A_PARENT_MAKE = {"PYTHON", "MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES"}

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="no make")


@pytest.fixture
def checkout(tmp_path: Path) -> Path:
    for name in ("Makefile", "pyproject.toml", "constraints.txt"):
        shutil.copy(ROOT / name, tmp_path / name)
    return tmp_path


def _plan(where: Path, *args: str) -> list[str]:
    """The commands `make -n` would run for the venv's stamp."""
    out = subprocess.run(
        ["make", "-n", STAMP, *args],
        cwd=where,
        capture_output=True,
        text=True,
        check=True,
        env={k: v for k, v in os.environ.items() if k not in _FROM_A_PARENT_MAKE},
    )
    return [line for line in out.stdout.splitlines() if not line.startswith("make:")]


def _venv_from(where: Path, executable: str) -> None:
    venv = where / ".venv"
    venv.mkdir()
    (venv / "pyvenv.cfg").write_text(f"home = /x\nexecutable = {executable}\n")
    (venv / ".installed-stamp").touch()


def test_a_fresh_checkout_makes_its_venv_from_the_chosen_interpreter(checkout: Path) -> None:
    plan = _plan(checkout, f"PYTHON={sys.executable}")
    assert plan[0] == f"{sys.executable} -m venv --clear .venv"


def test_the_system_python_is_the_default_where_it_is_new_enough(checkout: Path) -> None:
    first = _plan(checkout, f"SYSTEM_PYTHON={sys.executable}")[0]
    assert first.startswith(f"{sys.executable} -m venv"), first


def test_python3_on_the_path_where_there_is_no_system_python(checkout: Path) -> None:
    first = _plan(checkout, f"SYSTEM_PYTHON={checkout / 'no-such-python'}")[0]
    assert first.startswith("python3 -m venv"), first


def test_a_venv_from_the_same_interpreter_is_kept(checkout: Path) -> None:
    _venv_from(checkout, os.path.realpath(sys.executable))
    assert _plan(checkout, f"PYTHON={sys.executable}") == []


def test_a_venv_from_another_interpreter_is_made_again(checkout: Path) -> None:
    _venv_from(checkout, "/opt/another/bin/python3.11")
    plan = _plan(checkout, f"PYTHON={sys.executable}")
    assert plan and plan[0] == f"{sys.executable} -m venv --clear .venv"
