"""The project's MAVLink 2 dialect, generated with mavgen from aerocarry.xml on
first use and cached (never edited by hand), and the frame conversions at the
MAVLink edge.

MAVLink's standard messages use NED world and FRD body axes; ours (and the
aerocarry messages) use W = x forward, y left, z up and a FLU body. Both are a
rotation by pi about x: the conversion lives here only.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import math
import os
import shutil
import sys
import tempfile
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from onboard.cache import cache_dir
from onboard.model.frames import Array

os.environ.setdefault("MAVLINK20", "1")

XML = Path(__file__).with_name("aerocarry.xml")
_FLIP = np.diag([1.0, -1.0, -1.0])  # W (x fwd, y left, z up) <-> NED-like, FLU <-> FRD


def generate(out: Path, language: str = "Python3") -> None:
    """mavgen's code for aerocarry.xml (MAVLink 2): the Python module at out, or with
    language "C" the header-only C library in the directory out (each written whole,
    then moved into place: concurrent first uses see all of it or none)."""
    import pymavlink
    from pymavlink.generator import mavgen
    from pymavlink.generator.mavparse import PROTOCOL_2_0

    shipped = Path(pymavlink.__file__).parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(shipped / name, Path(tmp) / name)
        xml = Path(tmp) / XML.name
        shutil.copy(XML, xml)
        generated = Path(tmp) / ("aerocarry.py" if language == "Python3" else "include")
        opts = mavgen.Opts(
            str(generated),
            wire_protocol=PROTOCOL_2_0,
            language=language,
            validate=True,
            strict_units=False,
        )
        with contextlib.redirect_stdout(io.StringIO()):  # mavgen narrates to stdout
            ok = mavgen.mavgen(opts, [str(xml)])
        if not ok:
            raise RuntimeError(f"mavgen failed on {XML}")
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_suffix(f".{os.getpid()}.tmp")  # one per builder
        if generated.is_dir():
            shutil.copytree(generated, partial)
            with contextlib.suppress(OSError):  # another builder was first: theirs stays
                partial.rename(out)
            shutil.rmtree(partial, ignore_errors=True)
        else:
            shutil.copy(generated, partial)
            partial.replace(out)


def xml_digest() -> str:
    """The dialect's identity in the cache: its XML's hash and pymavlink's version (its
    generator, and the common.xml the dialect includes)."""
    from importlib.metadata import version

    return hashlib.sha256(XML.read_bytes() + version("pymavlink").encode()).hexdigest()[:16]


@cache
def dialect() -> ModuleType:
    """The generated pymavlink module for aerocarry.xml (MAVLink 2)."""
    digest = xml_digest()
    out_py = cache_dir() / "mavlink" / digest / "aerocarry.py"
    if not out_py.exists():
        generate(out_py)
    spec = importlib.util.spec_from_file_location(f"aerocarry_mavlink_{digest}", out_py)
    if spec is None or spec.loader is None:
        raise RuntimeError(f"cannot load {out_py}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def new_link(system_id: int, component_id: int) -> Any:
    """A MAVLink 2 encoder/decoder (the dialect's MAVLink class) with no file behind it."""
    mav = dialect().MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def pack(mav: Any, msg: Any) -> bytes:
    """The frame's bytes, with mav's sequence number (then advanced, as MAVLink.send
    does: msg.pack alone leaves it) and system ids."""
    data = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return data


def command_long(target_system: int, target_component: int, command: int, *params: float) -> Any:
    """COMMAND_LONG (confirmation 0) with params 1.. given, the rest zero."""
    p = [*params, *([0.0] * (7 - len(params)))]
    return dialect().MAVLink_command_long_message(target_system, target_component, command, 0, *p)


def parse(mav: Any, data: bytes) -> list[Any]:
    """Every whole, valid message in data; bad frames (CRC, unknown id) are dropped and
    counted in mav.bad_frames."""
    if not data:
        return []
    msgs = mav.parse_buffer(data) or []
    good = [m for m in msgs if m.get_type() != "BAD_DATA"]
    if len(good) != len(msgs):
        mav.bad_frames = getattr(mav, "bad_frames", 0) + len(msgs) - len(good)
    return good


FLOAT32_MAX = 3.4028234663852886e38


def float32_field(x: float) -> float:
    """x for a MAVLink float field: beyond float32's range it is +-inf (pymavlink's
    struct.pack raises OverflowError on a finite value it cannot hold); NaN stays NaN."""
    return math.copysign(math.inf, x) if abs(x) > FLOAT32_MAX else x


def vec_to_ned(v_W: Array) -> Array:
    """A vector from W (x fwd, y left, z up) or a FLU body to NED / FRD axes (or back)."""
    return _FLIP @ v_W


def quat_to_ned(q_WB: Array) -> Array:
    """q_WB (w, x, y, z; W z up, body FLU) -> MAVLink's q (NED world, FRD body).

    F R F with F = diag(1, -1, -1), a half turn about x: the vector part turns with it.
    """
    w, x, y, z = np.asarray(q_WB, dtype=np.float64).tolist()
    return np.array([w, x, -y, -z])


quat_from_ned = quat_to_ned  # the half turn is its own inverse
