"""The declarative config layer: every kind of bad value is named with the file, the
field and what it allows, from the range declared on the field."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import pytest
from pydantic import Field

from onboard.config import TABLE, Each, FieldProblem, In, Vec3, as_table, check, validate
from onboard.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    __pydantic_config__ = TABLE
    gain: Annotated[float, In(0.0, 2.0)] = 1.0
    lambda_: Annotated[float, In(0.0, 1.0), Field(alias="lambda")] = 0.5


@dataclass(frozen=True)
class Outer:
    __pydantic_config__ = TABLE
    count: Annotated[int, In(1, 9)]
    v: Annotated[Vec3, Each(-1.0, 1.0)]
    mode: Literal["a", "b"] = "a"
    inner: Inner = Inner()
    items: Annotated[tuple[Inner, ...], Field(min_length=1, max_length=2)] = (Inner(),)
    lo: Annotated[float, In(0.0, 10.0)] = 0.0
    hi: Annotated[float, In(0.0, 10.0)] = 1.0

    def __post_init__(self) -> None:
        if self.lo >= self.hi:
            raise FieldProblem("lo", "must be below hi")


F = Path("f.toml")
GOOD = {"count": 3, "v": [0.0, 0.5, -0.5]}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"count": 0}, "field 'count': must be in [1, 9], got 0"),
        ({"count": 2.5}, "field 'count': must be an integer in [1, 9], got 2.5"),
        ({"count": True}, "field 'count': must be an integer in [1, 9], got True"),
        ({"count": None}, "field 'count': missing; expected an integer in [1, 9]"),
        ({"v": [0.0, 2.0, 0.0]}, "field 'v[1]': must be in [-1, 1], got 2"),
        ({"v": [0.0, "x", 0.0]}, "field 'v[1]': must be a number in [-1, 1], got 'x'"),
        ({"v": [0.0, 0.0]}, "field 'v': must be a list of 3 numbers in [-1, 1], got [0.0, 0.0]"),
        ({"v": [0.0, float("nan"), 0.0]}, "field 'v[1]': must be a number in [-1, 1], got nan"),
        ({"mode": "c"}, "field 'mode': must be one of a, b; got 'c'"),
        ({"inner": 3}, "field 'inner': must be a table"),
        ({"inner": {"gian": 1.0}}, "field 'inner.gian': unknown field (check its spelling)"),
        ({"inner": {"lambda": 3.0}}, "field 'inner.lambda': must be in [0, 1], got 3"),
        ({"items": [{}, {}, {}]}, "field 'items': must have 1 to 2 entries, got 3"),
        ({"items": [{"gain": -1.0}]}, "field 'items[0].gain': must be in [0, 2], got -1"),
        ({"lo": 5.0, "hi": 4.0}, "field 'lo': must be below hi"),
    ],
)
def test_every_bad_value_names_the_file_the_field_and_the_range(
    change: dict[str, object], message: str
) -> None:
    data = {**GOOD, **change}
    data = {k: v for k, v in data.items() if v is not None}
    with pytest.raises(ConfigError) as err:
        validate(Outer, data, F)
    assert str(err.value) == f"f.toml: {message}"


def test_a_good_table_is_the_typed_value_and_serialises_back() -> None:
    o = validate(Outer, {**GOOD, "inner": {"lambda": 0.25}}, F)
    assert o.v == (0.0, 0.5, -0.5) and o.inner.lambda_ == 0.25 and o.count == 3
    table = as_table(o)
    assert table["inner"]["lambda"] == 0.25 and table["v"] == [0.0, 0.5, -0.5]
    assert validate(Outer, table, F) == o


def test_a_value_built_in_code_is_checked_against_the_same_ranges() -> None:
    check(Inner(gain=1.5), "x")
    with pytest.raises(ValueError, match=r"x.gain = 3.0: must be in \[0.0, 2.0\]"):
        check(Inner(gain=3.0), "x")


def test_the_config_code_needs_no_type_ignore() -> None:
    """Ranges on typed fields: nothing in the config code is cast past the checker."""
    root = Path(__file__).resolve().parents[2]
    config_code = [
        "onboard/config.py",
        "onboard/model/params.py",
        "onboard/daemon.py",
        "onboard/protocol/signing.py",
        "groundstation/mission.py",
        "hil/channels.py",
        "hil/sensors.py",
    ]
    found = []
    for rel in config_code:
        for n, line in enumerate((root / rel).read_text().splitlines(), 1):
            if "type: ignore" in line:
                found.append(f"{rel}:{n}")
    assert found == []
