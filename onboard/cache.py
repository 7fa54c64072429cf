"""Where generated and compiled code is kept: $AEROCARRY_CACHE (default
~/.cache/aerocarry), and in it numba's compiled kernels, one folder per version of
their sources.

numba's own cache (`cache=True`) keys a kernel on its own file's time stamp, but
keeps compiled into it every kernel it calls and every global it reads. A change in
another file (a callee in onboard/jit.py, a constant in onboard/model/params.py)
would leave a caller running the old code, silently. So the kernels are kept in
numba/<digest>, the digest over every source of the packages that hold kernels
(KERNEL_PACKAGES) and numba's version: any change there compiles them afresh (about
20 s for a lockstep run's). NUMBA_CACHE_DIR, when set, is left as it is.
"""

from __future__ import annotations

import hashlib
import os
from functools import cache
from importlib.metadata import version
from pathlib import Path

KERNEL_PACKAGES = ("onboard", "hil", "groundstation")  # every module with a numba kernel
ROOT = Path(__file__).resolve().parent.parent


def cache_dir() -> Path:
    """Where generated code is kept: $AEROCARRY_CACHE or ~/.cache/aerocarry."""
    root = os.environ.get("AEROCARRY_CACHE") or Path.home() / ".cache" / "aerocarry"
    return Path(root)


def source_digest(root: Path = ROOT, packages: tuple[str, ...] = KERNEL_PACKAGES) -> str:
    """The kernels' identity: every .py file of the packages under root (its path and
    bytes, in order) and numba's version."""
    h = hashlib.sha256(version("numba").encode())
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            h.update(b"\0" + path.relative_to(root).as_posix().encode() + b"\0")
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


@cache
def use_kernel_cache() -> str:
    """Point numba's cache at cache_dir()/numba/<source_digest()> (before any kernel is
    decorated; each module with kernels calls this first). Returns the folder numba
    uses."""
    import numba

    if os.environ.get("NUMBA_CACHE_DIR"):
        return str(getattr(numba.config, "CACHE_DIR", ""))
    folder = cache_dir() / "numba" / source_digest()
    setattr(numba.config, "CACHE_DIR", str(folder))  # noqa: B010 (not in numba's stubs)
    return str(folder)
