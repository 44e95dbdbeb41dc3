"""How close can a causal handover rule get to the oracle? Event A3 tuned over its offset, time-to-trigger and L3 filter.

The ablation study's goal asks a learned agent for >= 95 % of skylane.oracle's comm return (the best association of
the whole trajectory, known in advance) with fewer handovers than A3@vmax. This tool measures what the rule family the
goal compares against reaches at its best: 3GPP event A3 as TS 38.331 runs it (skylane.baselines.A3Policy, the
config's ``association.a3_offset_db`` = Off + Hys, ``a3_ttt_s`` = timeToTrigger in seconds, ``a3_filter_k`` = the
layer-3 filterCoefficient k) over a grid of the three, together with ``max-sir`` (A3 at 0 dB, TTT 0, no filter,
without the serving cell's priority), ``myopic`` (the present slot's Eq. 14 reward maximised, handover included) and
``sticky`` (the fewest handovers of a memoryless rule), all on the study's evaluation episodes
(v = 10 m/s, the autopilot at v_max, the same seeds and episodes as every study cell; slots of 1 s).

    skylane diagnose rule-ceiling [--seeds 5] [--episodes 64] [--n-bs 5 15 25] [--offset 0 1 2 3 4 6]
                                  [--ttt-s 0 1 2 4] [--k 0 4 8] [--config FILE] [--json OUT]

(``--ttt-s`` is in seconds, TS 38.331's timeToTrigger: TTT 0 hands over in the slot the condition first holds, what
this tool's former ``--ttt 1`` in slots meant; its former grid 1, 2, 3, 5 slots is 0, 1, 2, 4 s.)

Per BS count and rule it prints the IQM over seeds of comm optimality (per episode: comm return / oracle, then the
mean over episodes, as the study computes it), the HO rate and the transport return, then the rule with the highest
comm optimality.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from skylane.agents.evaluation import evaluate
from skylane.baselines import make_policy
from skylane.config import ConfigError, SkylaneConfig, with_overrides
from skylane.experiments.grid import Cell
from skylane.experiments.stats import iqm
from skylane.paper import diagnostics
from skylane.paper.budget import N_BS_ENDS
from skylane.paper.study import TARGET_SPEED

KEYS = ("comm_optimality", "ho_rate", "transport_return", "collision_rate")


def a3_config(offset_db: float, ttt_s: float, k: int, base: SkylaneConfig | None = None) -> SkylaneConfig:
    """``base`` (default: the paper's scenario) with the a3 rule's options set (validated: a value out of range
    raises ConfigError)."""
    return with_overrides(
        base or SkylaneConfig(),
        {"association.a3_offset_db": offset_db, "association.a3_ttt_s": ttt_s, "association.a3_filter_k": k},
    )


def rules(
    offsets: Sequence[float], ttts_s: Sequence[float], ks: Sequence[int], base: SkylaneConfig | None = None
) -> Iterator[tuple[str, Callable[[], Any]]]:
    """(name, factory) for every rule measured; a factory makes a fresh policy (A3 keeps per-UAV filter and timer
    state), A3 over offset x TTT x k from the config as a sweep cell's would be."""
    yield "sticky@vmax", lambda: make_policy("sticky@vmax")
    yield "max-sir@vmax", lambda: make_policy("max-sir@vmax")
    yield "myopic@vmax", lambda: make_policy("myopic@vmax")
    for offset, ttt, k in itertools.product(offsets, ttts_s, ks):
        config = a3_config(offset, ttt, k, base)
        yield f"a3(off={offset:g},ttt={ttt:g}s,k={k})@vmax", lambda c=config: make_policy("a3@vmax", c)


def measure(
    n_bs: int, seeds: int, episodes: int, factory: Callable[[], Any], base: SkylaneConfig | None = None
) -> dict[str, float]:
    """IQM over seeds of the per-seed episode means of KEYS, for one rule at one BS count of ``base``'s scenario
    (default: the paper's), and under ``per_seed`` those means seed by seed (a goal is judged cell by cell)."""
    per_seed = {key: [] for key in KEYS}
    for seed in range(seeds):
        cell = Cell("a3", TARGET_SPEED, n_bs, seed, 0, episodes, base or SkylaneConfig())
        summary = evaluate(cell.config(), factory(), episodes, seed=cell.eval_seed).summary
        for key in KEYS:
            per_seed[key].append(summary[key])
    return {key: float(iqm(np.asarray(values))) for key, values in per_seed.items()} | {
        "per_seed": {key: [float(v) for v in values] for key, values in per_seed.items()}
    }


def main(argv: list[str] | None = None) -> None:
    parser = diagnostics.parser("rule-ceiling", __doc__)  # no abbreviations: --ttt (slots) is not --ttt-s
    parser.add_argument("--seeds", type=int, default=5, help="evaluation seeds (the study's full budget: 5)")
    parser.add_argument(
        "--episodes", type=int, default=64, help="evaluation episodes per seed (full budget: 64)"
    )
    parser.add_argument("--n-bs", type=int, nargs="+", default=list(N_BS_ENDS))
    parser.add_argument(
        "--offset", "--hysteresis", type=float, nargs="+", default=[0, 1, 2, 3, 4, 6], help="A3 Off + Hys, dB"
    )
    parser.add_argument(
        "--ttt-s", type=float, nargs="+", default=[0, 1, 2, 4], help="A3 timeToTrigger, s (0: the first slot)"
    )
    parser.add_argument("--k", type=int, nargs="+", default=[0, 4, 8], help="L3 filterCoefficient (0: none)")
    parser.add_argument(
        "--config", help="the scenario as a TOML config (e.g. the spatial channel; default: the paper's)"
    )
    parser.add_argument("--json", help="also write the table as JSON rows to this file")
    args = parser.parse_args(argv)
    base = diagnostics.load_scenario(parser, args.config)
    try:
        grid = list(rules(args.offset, args.ttt_s, args.k, base))
    except ConfigError as err:
        parser.error(str(err))  # exit code 2, the field, the value and the allowed range

    rows = []
    for n_bs in args.n_bs:
        print(
            f"\n## {n_bs} BSs\n\n| rule | comm optimality | HO rate | transport | collisions |\n|---|---|---|---|---|"
        )
        best = None
        for name, factory in grid:
            row = {"rule": name, "n_bs": n_bs, **measure(n_bs, args.seeds, args.episodes, factory, base)}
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
        diagnostics.write_rows(args.json, rows)
