"""How close can a causal handover rule get to the oracle? Event A3 tuned over its hysteresis and time-to-trigger.

The ablation study's goal asks a learned agent for >= 95 % of skylane.oracle's comm return (the best association of
the whole trajectory, known in advance) with fewer handovers than A3@vmax. This tool measures what the rule family the
goal compares against reaches at its best: 3GPP event A3 (skylane.baselines.A3Policy) over a grid of hysteresis
(dB) and time-to-trigger (slots), together with ``max-sir`` (A3 at 0 dB, 1 slot, without the serving cell's
priority), ``myopic`` (the present slot's Eq. 14 reward maximised, handover included) and ``sticky`` (the fewest
handovers of a memoryless rule), all on the study's evaluation episodes
(v = 10 m/s, the autopilot at v_max, the same seeds and episodes as every study cell).

    python tools/rule_ceiling.py [--seeds 5] [--episodes 64] [--n-bs 5 15 25] [--json OUT]

Per BS count and rule it prints the IQM over seeds of comm optimality (per episode: comm return / oracle, then the
mean over episodes, as the study computes it), the HO rate and the transport return, then the rule with the highest
comm optimality.
"""

from __future__ import annotations

import argparse
import itertools
import json

import numpy as np

from skylane.agents.evaluation import evaluate
from skylane.baselines import A3Policy, make_policy
from skylane.config import SkylaneConfig
from skylane.experiments.grid import Cell
from skylane.experiments.stats import iqm
from skylane.experiments.study import TARGET_SPEED

KEYS = ("comm_optimality", "ho_rate", "transport_return", "collision_rate")


def rules(hysteresis: list[float], ttt: list[int]):
    """(name, factory) for every rule measured; a factory makes a fresh policy (A3 keeps per-UAV trigger state)."""
    yield "sticky@vmax", lambda: make_policy("sticky@vmax")
    yield "max-sir@vmax", lambda: make_policy("max-sir@vmax")
    yield "myopic@vmax", lambda: make_policy("myopic@vmax")
    for h, t in itertools.product(hysteresis, ttt):
        yield (
            f"a3(h={h:g},ttt={t})@vmax",
            lambda h=h, t=t: A3Policy(transport="vmax", hysteresis_db=h, time_to_trigger=t),
        )


def measure(n_bs: int, seeds: int, episodes: int, factory) -> dict[str, float]:
    """IQM over seeds of the per-seed episode means of KEYS, for one rule at one BS count."""
    per_seed = {key: [] for key in KEYS}
    for seed in range(seeds):
        cell = Cell("a3", TARGET_SPEED, n_bs, seed, 0, episodes, SkylaneConfig())
        summary = evaluate(cell.config(), factory(), episodes, seed=cell.eval_seed).summary
        for key in KEYS:
            per_seed[key].append(summary[key])
    return {key: float(iqm(np.asarray(values))) for key, values in per_seed.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="evaluation seeds (the study's full budget: 5)")
    parser.add_argument(
        "--episodes", type=int, default=64, help="evaluation episodes per seed (full budget: 64)"
    )
    parser.add_argument("--n-bs", type=int, nargs="+", default=[5, 15, 25])
    parser.add_argument("--hysteresis", type=float, nargs="+", default=[0, 1, 2, 3, 4, 6])
    parser.add_argument("--ttt", type=int, nargs="+", default=[1, 2, 3, 5])
    parser.add_argument("--json", help="also write the table as JSON rows to this file")
    args = parser.parse_args()

    rows = []
    for n_bs in args.n_bs:
        print(
            f"\n## {n_bs} BSs\n\n| rule | comm optimality | HO rate | transport | collisions |\n|---|---|---|---|---|"
        )
        best = None
        for name, factory in rules(args.hysteresis, args.ttt):
            row = {"rule": name, "n_bs": n_bs, **measure(n_bs, args.seeds, args.episodes, factory)}
            rows.append(row)
            print(
                f"| {name} | {100 * row['comm_optimality']:.1f} % | {100 * row['ho_rate']:.1f} % | "
                f"{row['transport_return']:.1f} | {100 * row['collision_rate']:.1f} % |",
                flush=True,
            )
            if best is None or row["comm_optimality"] > best["comm_optimality"]:
                best = row
        print(f"\nbest at {n_bs} BSs: {best['rule']} {100 * best['comm_optimality']:.1f} %")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
