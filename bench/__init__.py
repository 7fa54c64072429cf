"""Benchmarks of the hot paths: `make bench` (python -m bench)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def write_json(path: Path | str, results: Any) -> Path:
    """A benchmark's results as indented JSON at path (its folder made): the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    return out
