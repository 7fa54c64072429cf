"""The consensus graph of (18): which vehicles compare their mass estimates.

A setup's [consensus] table names a graph over its vehicles (numbered 1 to N in
grasp order): "all" (every pair), "ring" (each with the next, the last with the
first), "line" (each with the next) or its own `edges`. The graph is undirected and
must be connected, or the fleet cannot agree on one mass.

Each vehicle weighs its neighbours by 2 / (lambda_max d_i) (see
onboard.core.estimator.consensus_rate): the law is then Gamma_2 (2 / lambda_max)
D^-1 L, whose fastest mode is 2 Gamma_2 on any graph, the two vehicles' of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from onboard.config import TABLE, FieldProblem, In
from onboard.model.frames import Array

GraphKind = Literal["all", "ring", "line"]
Neighbours = tuple[tuple[int, ...], ...]  # vehicle index -> its neighbours' indices (0-based)
Edge = tuple[Annotated[int, In(1, 16)], Annotated[int, In(1, 16)]]


@dataclass(frozen=True)
class ConsensusGraph:
    """A setup's [consensus]: graph = "all" | "ring" | "line", or edges = [[1, 2], ...]
    (vehicles numbered 1 to N in grasp order; edges, when given, are the graph)."""

    __pydantic_config__ = TABLE
    graph: GraphKind = "all"
    edges: Annotated[tuple[Edge, ...], Field(max_length=120)] = ()

    def neighbours(self, n: int) -> Neighbours:
        """Each vehicle's neighbours (0-based); FieldProblem for a vehicle the setup does
        not have, a vehicle its own neighbour, or a graph that is not connected."""
        out: list[set[int]] = [set() for _ in range(n)]
        for i, j in self._pairs(n):
            out[i].add(j)
            out[j].add(i)
        nb = tuple(tuple(sorted(s)) for s in out)
        if n > 1 and algebraic_connectivity(nb) < 1e-9:
            raise FieldProblem(
                "consensus.edges" if self.edges else "consensus.graph",
                "the graph is not connected: the fleet could not agree on one mass",
            )
        return nb

    def _pairs(self, n: int) -> set[tuple[int, int]]:
        if not self.edges:
            if self.graph == "all":
                return {(i, j) for i in range(n) for j in range(i + 1, n)}
            pairs = {(i, i + 1) for i in range(n - 1)}
            return pairs | {(0, n - 1)} if self.graph == "ring" and n > 2 else pairs
        pairs = set()
        for k, (a, b) in enumerate(self.edges):
            for v in (a, b):
                if not 1 <= v <= n:
                    what = f"vehicle {v}: the setup has vehicles 1 to {n}"
                    raise FieldProblem(f"consensus.edges[{k}]", what)
            if a == b:
                raise FieldProblem(f"consensus.edges[{k}]", f"vehicle {a} with itself")
            pairs.add((min(a, b) - 1, max(a, b) - 1))
        return pairs


def laplacian(neighbours: Neighbours) -> Array:
    """L = D - A of the graph (N, N)."""
    n = len(neighbours)
    L = np.zeros((n, n))
    for i, nb in enumerate(neighbours):
        L[i, i] = len(nb)
        for j in nb:
            L[i, j] = -1.0
    return L


def algebraic_connectivity(neighbours: Neighbours) -> float:
    """lambda_2 of L (0 when not connected, and for one vehicle)."""
    if len(neighbours) < 2:
        return 0.0
    return float(np.sort(np.linalg.eigvalsh(laplacian(neighbours)))[1])


def normalised_spectrum(neighbours: Neighbours) -> Array:
    """The eigenvalues of D^-1 L, ascending (real: similar to D^-1/2 L D^-1/2)."""
    d = np.array([max(len(nb), 1) for nb in neighbours], dtype=float)
    s = 1.0 / np.sqrt(d)
    return np.sort(np.linalg.eigvalsh(s[:, None] * laplacian(neighbours) * s[None, :]))


def weighted_laplacian(neighbours: Neighbours) -> Array:
    """diag(w_i) L: the consensus law of (18) with each vehicle's weight on it."""
    n = len(neighbours)
    return np.diag([consensus_weight(neighbours, i) for i in range(n)]) @ laplacian(neighbours)


def consensus_weight(neighbours: Neighbours, i: int) -> float:
    """Vehicle i's factor on Gamma_2 per neighbour: 2 / (lambda_max(D^-1 L) d_i); 1 for
    two vehicles, the paper's (18)."""
    d = len(neighbours[i])
    if d == 0:
        return 0.0
    lam = float(normalised_spectrum(neighbours)[-1])
    return 1.0 if d == 1 and len(neighbours) == 2 else 2.0 / (lam * d)
