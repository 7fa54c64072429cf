"""numba's compiled kernels kept one folder per version of their sources (onboard.cache):
a changed callee in another file is compiled afresh into its callers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numba

from onboard.cache import KERNEL_PACKAGES, ROOT, cache_dir, source_digest

CALLEE = "import numba\n\n@numba.njit(cache=True)\ndef f():\n    return {value}\n"
CALLER = (
    "import numba\nfrom kpkg.callee import f\n\n@numba.njit(cache=True)\ndef g():\n    return f()\n"
)


def _package(root: Path, value: int) -> None:
    pkg = root / "kpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(CALLEE.format(value=value))
    if not (pkg / "caller.py").exists():  # the caller's file is never touched
        (pkg / "caller.py").write_text(CALLER)


def _run(root: Path, cache: Path, keyed: bool) -> int:
    """kpkg.caller.g() in a fresh interpreter, numba's cache in cache (keyed: in the
    folder of kpkg's digest, as use_kernel_cache does for the project's packages)."""
    folder = cache / source_digest(root, ("kpkg",)) if keyed else cache
    code = (
        "import numba, sys\n"
        f"numba.config.CACHE_DIR = {str(folder)!r}\n"
        f"sys.path.insert(0, {str(root)!r})\n"
        "from kpkg.caller import g\n"
        "print(g())\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(done.stdout.strip())


def test_a_changed_callee_reaches_its_cached_caller(tmp_path: Path) -> None:
    """With numba's cache alone the caller keeps its compiled copy of the old callee
    (the fault this module exists for: the control); in a folder per digest it
    compiles afresh."""
    for keyed in (False, True):
        root, cache = tmp_path / f"src{keyed}", tmp_path / f"cache{keyed}"
        root.mkdir()
        _package(root, 1)
        assert _run(root, cache, keyed) == 1
        _package(root, 2)
        assert _run(root, cache, keyed) == (2 if keyed else 1)


def test_every_module_with_a_kernel_is_in_a_kernel_package() -> None:
    """A kernel outside KERNEL_PACKAGES would keep a changed callee's old code."""
    others = [  # the project's other folders; not .venv's or a cache's
        top
        for top in ROOT.iterdir()
        if top.is_dir() and not top.name.startswith(".")
        and top.name not in (*KERNEL_PACKAGES, "tests", "out")
    ]  # fmt: skip
    assert ROOT / "hil" not in others and ROOT / "bench" in others
    outside = [
        path.relative_to(ROOT).as_posix()
        for top in others
        for path in top.rglob("*.py")
        if "@jit" in (text := path.read_text()) or "njit" in text
    ]
    assert outside == []


def test_the_digest_follows_every_source_of_the_kernel_packages(tmp_path: Path) -> None:
    for package in KERNEL_PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            copy = tmp_path / path.relative_to(ROOT)
            copy.parent.mkdir(parents=True, exist_ok=True)
            copy.write_bytes(path.read_bytes())
    assert source_digest(tmp_path) == source_digest()  # the files, not where they are
    (tmp_path / "README.md").write_text("not a source")
    assert source_digest(tmp_path) == source_digest()
    params = tmp_path / "onboard" / "model" / "params.py"  # constants kernels read
    params.write_text(params.read_text() + "\n# changed\n")
    assert source_digest(tmp_path) != source_digest()


def test_the_project_kernels_use_the_folder_of_their_digest() -> None:
    import onboard.jit  # noqa: F401 (its import points numba's cache)

    used = Path(getattr(numba.config, "CACHE_DIR", ""))
    assert used == cache_dir() / "numba" / source_digest()
