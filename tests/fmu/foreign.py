"""A 'foreign' FMU for the interface tests: one of ours with variables taken out of, or
changed in, its modelDescription.xml (the binary is untouched)."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path


def _renumber_outputs(text: str) -> str:
    """<ModelStructure><Outputs> listing the outputs that are left, by their new index."""
    causalities = re.findall(
        r'<ScalarVariable name="[^"]*" valueReference="\d+" causality="(\w+)"', text
    )
    unknowns = "".join(
        f'      <Unknown index="{k + 1}" dependencies=""/>\n'
        for k, c in enumerate(causalities)
        if c == "output"
    )
    start = text.index("<Outputs>") + len("<Outputs>\n")
    end = text.index("    </Outputs>")
    return text[:start] + unknowns + text[end:]


def edited_fmu(
    src: Path, dst: Path, drop: tuple[str, ...] = (), replace: tuple[tuple[str, str], ...] = ()
) -> Path:
    """A copy of src without the ScalarVariables named in drop and with each (old, new)
    text replacement applied to its modelDescription.xml."""
    with zipfile.ZipFile(src) as z:
        text = z.read("modelDescription.xml").decode()
    for name in drop:
        start = text.index(f'<ScalarVariable name="{name}"')
        end = text.index("</ScalarVariable>", start) + len("</ScalarVariable>")
        text = text[:start] + text[end:]
    for old, new in replace:
        if old not in text:
            raise ValueError(f"{old!r} is not in {src}'s modelDescription.xml")
        text = text.replace(old, new)
    text = _renumber_outputs(text)
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w") as out:
        for item in z.namelist():
            data = text.encode() if item == "modelDescription.xml" else z.read(item)
            out.writestr(item, data)
    return dst
