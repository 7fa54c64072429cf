"""bench.instructions' reading of callgrind's output: each shared object's own costs,
names given once and referred to by number after, a call's inclusive cost left out."""

from __future__ import annotations

from pathlib import Path

from bench.instructions import group_of, object_costs, summarise

# callgrind's format with name compression: "(n) name" once, "(n)" after; a calls= line
# is followed by the call's inclusive cost, which is the callee's, not the caller's
OUT = """\
version: 1
creator: callgrind-3.19.0
events: Ir I1mr D1mr D1mw ILmr DLmr DLmw
ob=(1) /usr/lib/libpython3.11.so.1.0
fl=(1) ceval.c
fn=(1) _PyEval_EvalFrameDefault
10 1000 10 5 1 0 0 0
+2 500 5
cob=(2) /opt/site-packages/mujoco/libmujoco.so.4.1.0
cfi=(2) engine.c
cfn=(2) mj_step
calls=1 0
12 700 7 3 0 0 1 0
ob=(2)
fl=(2)
fn=(2)
0 700 7 3 0 0 1 0
ob=(3) ???
fl=(3) ???
fn=(3) 0x0000000031bc270
0 40 1
ob=(1)
fl=(1)
fn=(1)
20 60
totals: 2300 30 11 1 0 1 0
"""


def test_own_costs_by_object_leave_out_the_calls_inclusive_cost(tmp_path: Path) -> None:
    path = tmp_path / "callgrind.out"
    path.write_text(OUT)
    events, costs = object_costs(path)
    assert events == ["Ir", "I1mr", "D1mr", "D1mw", "ILmr", "DLmr", "DLmw"]
    python, mujoco, jit = (
        "/usr/lib/libpython3.11.so.1.0",
        "/opt/site-packages/mujoco/libmujoco.so.4.1.0",
        "???",
    )
    assert costs[python][:3] == [1560, 15, 5]  # 1000 + 500 + 60, not the call's 700
    assert costs[mujoco][:3] == [700, 7, 3]  # once, as its own
    assert costs[jit][:2] == [40, 1]
    total = sum(row[0] for row in costs.values())
    assert total == 2300  # what callgrind's totals line says


def test_groups_and_per_tick(tmp_path: Path) -> None:
    path = tmp_path / "callgrind.out"
    path.write_text(OUT)
    s = summarise(path, ticks=10)
    assert s["per_tick"]["Ir"] == 230.0
    groups = s["by_group_per_tick"]
    assert groups["Python interpreter"]["Ir"] == 156.0
    assert groups["MuJoCo"]["Ir"] == 70.0
    assert next(iter(groups)) == "Python interpreter"  # largest first
    assert group_of("???").startswith("compiled kernels")
    assert group_of("/x/numpy/_core/_multiarray_umath.cpython-311.so") == "NumPy"
    assert group_of("/x/libfoo.so") == "other libraries"
