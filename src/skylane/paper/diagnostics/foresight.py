"""How much foresight does a given fraction of the comm optimum take? The receding-horizon planner on the study's
evaluation episodes.

skylane.oracle's optimum knows the whole episode in advance; a policy knows the present slot. Between the two,
``skylane.oracle.lookahead_comm_return`` plans over the present slot and the next ``horizon`` ones (known exactly) and
takes the first step, slot after slot. Its comm optimality (per episode: its comm return / the optimum, then the mean
over episodes and the IQM over seeds, as the ablation study computes it) against the horizon says how far ahead a
policy would have to see to come within, say, 95 % of the optimum. ``horizon = 0`` is the myopic maximiser of Eq. 14's
present-slot reward, a causal rule.

The trajectories are those the study's rule cells fly (v = 10 m/s, the autopilot at v_max, the same seeds and
episodes as every study cell); a UAV's motion and its candidates' SIRs do not depend on its association, so any
association policy flies them.

    skylane diagnose foresight [--seeds 5] [--episodes 64] [--n-bs 5 15 25] [--horizons 0 1 2 3 5 10 39]
                               [--config FILE] [--json OUT]
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np

from skylane.agents.evaluation import EVAL_BATCH, _Trajectories, evaluation_seed
from skylane.baselines import make_policy
from skylane.config import SkylaneConfig
from skylane.env.core import AerialHighwayCore
from skylane.experiments.grid import Cell
from skylane.experiments.stats import iqm
from skylane.oracle import best_comm_return, lookahead_comm_return
from skylane.paper import diagnostics
from skylane.paper.budget import N_BS_ENDS
from skylane.paper.study import TARGET_SPEED


def trajectories(
    config: SkylaneConfig, episodes: int, seed: int
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(cand, sir_db, flying) [T, E, U, K] of ``episodes`` evaluation episodes flown by a3@vmax, chunk by chunk as
    skylane.agents.evaluate flies them (so episode i here is episode i of every study cell of this seed)."""
    for chunk in range(math.ceil(episodes / EVAL_BATCH)):
        n_envs = min(EVAL_BATCH, episodes - chunk * EVAL_BATCH)
        core = AerialHighwayCore(config, n_envs)
        policy = make_policy("a3@vmax", config)
        record = _Trajectories(core, config.episode.duration)
        obs, mask = core.reset(evaluation_seed(seed, chunk))
        counted = np.ones(n_envs, dtype=bool)
        while counted.any():
            record.record(core, counted)
            res = core.step(*policy.act(core, obs, mask))
            counted &= ~res.episode_done  # only each env copy's first episode counts
            obs, mask = res.obs, res.mask
        T = record.slots
        yield record.cand[:T], record.sir_db[:T], record.flying[:T]


def measure(
    n_bs: int, seeds: int, episodes: int, horizons: Sequence[int], base: SkylaneConfig | None = None
) -> dict[str, float]:
    """IQM over seeds of each horizon's comm optimality and HO rate (per episode, as the env's ``ho_rate``: the
    handovers of its UAVs / their flying slots; then the mean over episodes), in ``base``'s scenario (default: the
    paper's; under a random channel the planner and the oracle see the SIRs the episode realises), and under
    ``per_seed`` each seed's values (a goal is judged cell by cell)."""
    ratio = {h: [] for h in horizons}
    rate = {h: [] for h in horizons}
    for seed in range(seeds):
        cell = Cell("a3", TARGET_SPEED, n_bs, seed, 0, episodes, base or SkylaneConfig())
        config = cell.config()
        ref, w3 = config.reward.sir_ref_db, config.reward.w3
        per_ep = {h: ([], []) for h in horizons}
        for cand, sir, flying in trajectories(config, episodes, cell.eval_seed):
            best, _ = best_comm_return(cand, sir, flying, ref, w3)
            slots = np.maximum(flying.sum(axis=(0, 2)), 1)
            for h in horizons:
                got, handovers = lookahead_comm_return(cand, sir, flying, h, ref, w3)
                per_ep[h][0].extend((got.mean(axis=1) / best.mean(axis=1)).tolist())
                per_ep[h][1].extend((handovers.sum(axis=1) / slots).tolist())
        for h in horizons:
            ratio[h].append(np.mean(per_ep[h][0]))
            rate[h].append(np.mean(per_ep[h][1]))
    return {
        **{f"optimality_h{h}": float(iqm(np.asarray(ratio[h]))) for h in horizons},
        **{f"ho_rate_h{h}": float(iqm(np.asarray(rate[h]))) for h in horizons},
        "per_seed": {
            **{f"optimality_h{h}": [float(v) for v in ratio[h]] for h in horizons},
            **{f"ho_rate_h{h}": [float(v) for v in rate[h]] for h in horizons},
        },
    }


def main(argv: list[str] | None = None) -> None:
    parser = diagnostics.parser("foresight", __doc__)
    parser.add_argument("--seeds", type=int, default=5, help="evaluation seeds (the study's full budget: 5)")
    parser.add_argument(
        "--episodes", type=int, default=64, help="evaluation episodes per seed (full budget: 64)"
    )
    parser.add_argument("--n-bs", type=int, nargs="+", default=list(N_BS_ENDS))
    parser.add_argument("--horizons", type=int, nargs="+", default=[0, 1, 2, 3, 5, 10, 39])
    parser.add_argument(
        "--config", help="the scenario as a TOML config (e.g. the spatial channel; default: the paper's)"
    )
    parser.add_argument("--json", help="also write the rows as JSON to this file")
    args = parser.parse_args(argv)
    base = diagnostics.load_scenario(parser, args.config)

    rows = []
    print("| BSs | " + " | ".join(f"h = {h}" for h in args.horizons) + " |")
    print("|---" * (len(args.horizons) + 1) + "|")
    for n_bs in args.n_bs:
        row = {"n_bs": n_bs, **measure(n_bs, args.seeds, args.episodes, args.horizons, base)}
        rows.append(row)
        cells = [
            f"{100 * row[f'optimality_h{h}']:.1f} % (HO {100 * row[f'ho_rate_h{h}']:.1f} %)"
            for h in args.horizons
        ]
        print(f"| {n_bs} | " + " | ".join(cells) + " |", flush=True)
    if args.json:
        diagnostics.write_rows(args.json, rows)
