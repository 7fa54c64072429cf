"""A link's C frames: a generator's C library and a wrapper of ours, compiled once
with the C compiler ($CC, default cc) into a shared library cached by digest, and
loaded with ctypes. Used by mav_codec (mavgen's C) and arm_can (cantools' C)."""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path


def compiler() -> str:
    return os.environ.get("CC", "cc")


def digest(*parts: bytes) -> str:
    """The library's identity in the cache: its inputs and the compiler's name."""
    return hashlib.sha256(b"\0".join((*parts, compiler().encode()))).hexdigest()[:16]


def compile_shared(source: Path, include: Path, out_so: Path) -> None:
    """cc -O2 -shared source -I include -o out_so, written whole then moved into
    place (concurrent first uses see all of it or none)."""
    cc = compiler()
    if shutil.which(cc) is None:
        raise FileNotFoundError(f"no C compiler {cc!r} on PATH (set CC)")
    out_so.parent.mkdir(parents=True, exist_ok=True)
    partial = out_so.with_suffix(f".{os.getpid()}.tmp")
    cmd = [cc, "-O2", "-shared", "-fPIC", "-w", "-I", str(include), str(source), "-o", str(partial)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr}")
    partial.replace(out_so)


def library(
    switch: str,
    cache: Path,
    inputs: tuple[bytes, ...],
    generate: Callable[[Path], None],
    source: Path,
    what: str,
) -> ctypes.PyDLL | None:
    """The library of source, in cache/<digest of inputs, source, compiler>/, built
    first if missing: generate(include_dir) writes the generator's C there, then source
    is compiled against it. None when the environment's switch is "0", and (with a
    warning naming what falls back) when it cannot be built or loaded."""
    if os.environ.get(switch, "1") == "0":
        return None
    so = cache / digest(*inputs, source.read_bytes()) / f"{source.stem}.so"
    try:
        if not so.exists():
            with tempfile.TemporaryDirectory() as tmp:
                include = Path(tmp) / "include"
                generate(include)
                compile_shared(source, include, so)
        return ctypes.PyDLL(str(so))  # holds the GIL: the libraries keep state
    except (OSError, RuntimeError) as exc:
        warnings.warn(f"{what} C frames unavailable, Python only: {exc}", stacklevel=3)
        return None
