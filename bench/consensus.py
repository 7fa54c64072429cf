"""Consensus of (18) over a graph: the rate the fleet's estimates agree at, against the
graph's algebraic connectivity.

    python -m bench.consensus [--plot FILE] [--delay-s S]

For each graph the consensus part of (18) alone, with each vehicle's weight on it
(onboard.model.graph.consensus_weight) and Gamma_2 of the vehicle file, is integrated
from estimates apart (seeded), every neighbour's estimate and the vehicle's own echo
--delay-s old. The spread's decay rate is fitted between 30 % and 0.1 % of its start;
undelayed it is Gamma_2 lambda_2(W L), W the weights. Prints a table, draws FILE.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from onboard.core.estimator import consensus_rate
from onboard.model.graph import (
    ConsensusGraph,
    Neighbours,
    algebraic_connectivity,
    weighted_laplacian,
)
from onboard.model.params import CONFIG_DIR, load_vehicle

GRAPHS = [("all", n) for n in (2, 3, 4, 6, 8)] + [("ring", n) for n in (4, 6, 8)]
GRAPHS += [("line", n) for n in (3, 4, 6, 8)]
DT_S = 0.001


def decay_rate(nb: Neighbours, gamma2: float, delay_s: float, seed: int = 0) -> float:
    """The spread's fitted exponential decay rate (1/s)."""
    n = len(nb)
    WL = weighted_laplacian(nb)
    lag = round(delay_s / DT_S)
    m = np.random.default_rng(seed).uniform(-0.5, 0.5, n)
    history = [m.copy()] * (lag + 1)
    spreads = []
    for _ in range(round(30.0 / DT_S)):
        old = history[-1 - lag]
        m = m - DT_S * gamma2 * (WL @ old)  # neighbours and echo as old: (18) on the echo
        history.append(m.copy())
        history = history[-(lag + 1) :]
        spreads.append(float(m.max() - m.min()))
        if spreads[-1] < 1e-4 * spreads[0]:
            break
    s = np.array(spreads) / spreads[0]
    k = np.nonzero((s < 0.3) & (s > 1e-3))[0]
    t = k * DT_S
    return float(-np.polyfit(t, np.log(s[k]), 1)[0])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.consensus", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--plot", type=Path, default=Path("out/bench/consensus.png"), help="the plot's file"
    )
    p.add_argument(
        "--delay-s", type=float, default=0.06, help="the estimates' age (s); default 0.06"
    )
    args = p.parse_args(argv)
    # the vehicle file's Gamma_2 as the node holds it to the delay bound (consensus_rate)
    gains = load_vehicle(CONFIG_DIR / "firefly_2dof.toml").estimator
    gamma2 = consensus_rate(gains, args.delay_s)
    rows = []
    print(f"Gamma_2 = {gamma2:g} /s, estimates {args.delay_s * 1e3:g} ms old")
    head = ("graph", "N", "lambda2(L)", "lambda2(WL)", "rate 1/s", "to 1 %")
    print("{:<6} {:>2} {:>10} {:>11} {:>9} {:>7}".format(*head))
    for kind, n in GRAPHS:
        nb = ConsensusGraph(kind).neighbours(n)  # type: ignore[arg-type]
        lam2_w = float(np.sort(np.linalg.eigvals(weighted_laplacian(nb)).real)[1])
        rate = decay_rate(nb, gamma2, args.delay_s)
        rows.append((kind, n, algebraic_connectivity(nb), lam2_w, rate))
        to_1pct = math.log(100.0) / rate
        print(
            f"{kind:<6} {n:>2} {rows[-1][2]:>10.3f} {lam2_w:>11.3f} {rate:>9.2f} {to_1pct:>6.2f}s"
        )
    _plot(rows, gamma2, args.delay_s, args.plot)
    print(f"wrote {args.plot}")
    return 0


def _plot(
    rows: list[tuple[str, int, float, float, float]], gamma2: float, delay_s: float, out: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for kind, marker in (("all", "o"), ("ring", "s"), ("line", "^")):
        pts = [r for r in rows if r[0] == kind]
        ax.scatter([r[3] for r in pts], [r[4] for r in pts], marker=marker, label=kind)
        for r in pts:
            ax.annotate(
                f"{r[1]}", (r[3], r[4]), textcoords="offset points", xytext=(4, 3), fontsize=8
            )
    x = np.linspace(0.0, max(r[3] for r in rows) * 1.05, 50)
    ax.plot(x, gamma2 * x, "k--", lw=0.8, label=r"$\Gamma_2\,\lambda_2(WL)$, undelayed")
    ax.set_xlabel(r"algebraic connectivity of the weighted graph, $\lambda_2(WL)$")
    ax.set_ylabel("spread's decay rate (1/s)")
    ax.set_title(f"Consensus (18) over a graph: N vehicles, estimates {delay_s * 1e3:g} ms old")
    ax.legend()
    ax.grid(alpha=0.3)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
