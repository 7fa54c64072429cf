"""Build the project's FMUs from source with the system C compiler: generate
modelDescription.xml and vars.h from the spec, compile the model with the
generic FMI 2.0 slave (headers from fmpy), zip, validate with fmpy. Cached by a
hash of everything that goes in; nothing binary is committed."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import fmpy

from fmu.errors import BuildError
from fmu.models import spec_for
from fmu.spec import FmuSpec, model_description, vars_header

HERE = Path(__file__).parent
C_DIR = HERE / "c"
MODELS_DIR = HERE / "models"
PLATFORM = "linux64"


def fmi_headers() -> Path:
    return Path(fmpy.__file__).parent / "c-code"


def cache_root() -> Path:
    root = os.environ.get("AEROCARRY_CACHE") or Path.home() / ".cache" / "aerocarry"
    return Path(root) / "fmu"


def _digest(spec: FmuSpec) -> str:
    h = hashlib.sha256()
    for p in (MODELS_DIR / spec.source, C_DIR / "fmi2_slave.c", HERE / "spec.py"):
        h.update(p.read_bytes())
    h.update(repr(spec).encode())
    return h.hexdigest()[:16]


def build(spec: FmuSpec, out_dir: Path, cc: str = "gcc") -> Path:
    """Compile spec into out_dir/IDENTIFIER.fmu and validate it; its path."""
    source_text = (MODELS_DIR / spec.source).read_text()
    guid = spec.guid(source_text)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "sources").mkdir()
        bin_dir = root / "binaries" / PLATFORM
        bin_dir.mkdir(parents=True)
        (root / "modelDescription.xml").write_text(model_description(spec, guid))
        (root / "sources" / "vars.h").write_text(vars_header(spec, guid))
        shutil.copy(MODELS_DIR / spec.source, root / "sources" / spec.source)
        shutil.copy(C_DIR / "fmi2_slave.c", root / "sources" / "fmi2_slave.c")
        cmd = [
            cc,
            "-shared",
            "-fPIC",
            "-O2",
            "-Wall",
            "-std=c99",
            "-D_POSIX_C_SOURCE=200809L",
            f"-I{root / 'sources'}",
            f"-I{fmi_headers()}",
            str(root / "sources" / spec.source),
            "-o",
            str(bin_dir / f"{spec.identifier}.so"),
            "-Wl,--no-undefined",
            "-lm",
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise BuildError(f"{spec.identifier}: {cc} failed:\n{done.stderr}")
        fmu_path = out_dir / f"{spec.identifier}.fmu"
        partial = fmu_path.with_suffix(f".{os.getpid()}.partial")  # one per builder
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            for f in sorted(root.rglob("*")):
                if f.is_file():
                    z.write(f, f.relative_to(root).as_posix())
        problems = validate(partial)
        if problems:
            partial.unlink()
            raise BuildError(f"{spec.identifier}: fmpy validate: " + "; ".join(problems))
        partial.replace(fmu_path)  # atomic: concurrent first uses see a whole file
    return fmu_path


def validate(fmu_path: Path) -> list[str]:
    """What fmpy's validation finds wrong ([] when nothing)."""
    from fmpy.validation import validate_fmu

    return [str(p) for p in validate_fmu(str(fmu_path))]


def fmu_path(identifier: str, n_vehicles: int = 2) -> Path:
    """The built FMU of one of the project's models (the plant for n_vehicles), built on
    first use and cached."""
    spec = spec_for(identifier, n_vehicles)
    out = cache_root() / _digest(spec)
    path = out / f"{identifier}.fmu"
    if not path.exists():
        build(spec, out)
    return path
