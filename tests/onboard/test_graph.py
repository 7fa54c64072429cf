"""The consensus graph: its neighbours, its checks, and each vehicle's weight on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from onboard.errors import ConfigError
from onboard.model.graph import (
    ConsensusGraph,
    algebraic_connectivity,
    consensus_weight,
    weighted_laplacian,
)
from onboard.model.params import CONFIG_DIR, load_setup


def test_the_named_graphs() -> None:
    assert ConsensusGraph("all").neighbours(4) == ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))
    assert ConsensusGraph("ring").neighbours(4) == ((1, 3), (0, 2), (1, 3), (0, 2))
    assert ConsensusGraph("line").neighbours(4) == ((1,), (0, 2), (1, 3), (2,))
    assert ConsensusGraph(edges=((1, 2), (2, 3), (3, 1))).neighbours(3) == ((1, 2), (0, 2), (0, 1))
    assert ConsensusGraph("ring").neighbours(2) == ((1,), (0,))


def test_algebraic_connectivity_of_a_ring_and_a_complete_graph() -> None:
    ring = ConsensusGraph("ring").neighbours(8)
    assert algebraic_connectivity(ring) == pytest.approx(2.0 - 2.0 * np.cos(2 * np.pi / 8))
    assert algebraic_connectivity(ConsensusGraph("all").neighbours(8)) == pytest.approx(8.0)


GRAPHS = [(ConsensusGraph(k), n) for k in ("all", "ring", "line") for n in (2, 3, 5, 8)]
STAR = ConsensusGraph(edges=((1, 2), (1, 3), (1, 4), (4, 5)))


@pytest.mark.parametrize(("graph", "n"), [*GRAPHS, (STAR, 5)])
def test_the_weighted_laws_fastest_mode_is_the_two_vehicles(graph: ConsensusGraph, n: int) -> None:
    """diag(w_i) L has largest eigenvalue 2 on any graph: the delay bound of two vehicles."""
    nb = graph.neighbours(n)
    lam = np.linalg.eigvals(weighted_laplacian(nb)).real
    assert lam.max() == pytest.approx(2.0)
    assert consensus_weight(((1,), (0,)), 0) == 1.0  # the paper's two vehicles, exactly


def _ring_setup(tmp_path: Path, consensus: str) -> Path:
    f = tmp_path / "ring.toml"
    f.write_text(
        f'name = "mine"\nvehicle = "{CONFIG_DIR / "firefly_2dof.toml"}"\n'
        '[payload]\nshape = "ring"\nmass_kg = 1.12\nring_radius_m = 1.0\nradius_m = 0.015\n'
        "[layout]\nvehicles = 8\ninitial_arm_deg = [50.0, -50.0]\n" + consensus
    )
    return f


def test_a_graph_naming_a_missing_vehicle_is_refused(tmp_path: Path) -> None:
    f = _ring_setup(tmp_path, "[consensus]\nedges = [[1, 2], [2, 9]]\n")
    with pytest.raises(ConfigError) as err:
        load_setup(f)
    msg = str(err.value)
    assert str(f) in msg and "field 'consensus.edges[1]'" in msg and "vehicle 9" in msg


def test_a_graph_that_is_not_connected_is_refused(tmp_path: Path) -> None:
    edges = "[consensus]\nedges = [[1, 2], [2, 3], [3, 4], [5, 6], [6, 7], [7, 8]]\n"
    with pytest.raises(ConfigError, match=r"field 'consensus.edges': the graph is not connected"):
        load_setup(_ring_setup(tmp_path, edges))


def test_a_setups_graph_reaches_its_vehicles(tmp_path: Path) -> None:
    s = load_setup(_ring_setup(tmp_path, '[consensus]\ngraph = "ring"\n'))
    assert s.neighbours[0] == (1, 7) and s.neighbours[4] == (3, 5)
    assert load_setup(_ring_setup(tmp_path, "")).neighbours[0] == (1, 2, 3, 4, 5, 6, 7)
