"""The numbers a refactor must not change: two short training runs and two rule evaluations, written to JSON.

    python tools/regression_values.py --out before.json      # before the refactor
    python tools/regression_values.py --out after.json       # after it, on the same machine
    cmp before.json after.json                               # byte-identical, or the refactor changed a number

Two kinds of values:

- ``portable``: the rule evaluations (the simulator alone) and a training run whose actions are all random
  (epsilon held at 1, so the trajectory never depends on the network): the learner still makes a few hundred
  updates, but no float difference can feed back into the episodes. Another CPU's rounding moves these by about
  1e-15 (simulator) and 1e-6 (the network after its updates); tests/test_regression.py holds them against
  tests/fixtures/regression.json with tolerances that hold across CPUs.
- ``same_cpu``: a short training run with the usual epsilon schedule. Greedy actions feed the network's values back
  into the episodes, so another CPU's rounding can change them beyond any tolerance: they are compared
  byte-for-byte, on one machine, by the command above.

Values are written with ``repr`` precision (17 significant digits), so the files compare byte-for-byte.
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from skylane.agents import evaluate, load_policy, train
from skylane.baselines import make_policy
from skylane.config import SkylaneConfig, with_overrides

EVAL_EPISODES = 16
SHORT = {
    "episode.duration": 20,
    "bs.n_bs": 10,
    "agent.dqn.learning_starts": 200,
    "agent.dqn.buffer_size": 5000,
}


def _summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    keys = ("transport_return", "comm_return", "handovers", "ho_rate", "collision_rate", "mean_speed")
    return {k: float(np.sum([r[k] for r in rows])) for k in keys}


def _training(config: SkylaneConfig, episodes: int, greedy_eval: bool) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as out:
        result = train(config, episodes, out, progress=False, tensorboard=False)
        policy = load_policy(result.checkpoint)
        weights = torch.cat([p.detach().reshape(-1) for p in policy.learner.online.parameters()])
        with open(result.metrics_csv, newline="") as fh:
            rows = [{k: float(v) for k, v in r.items() if k != "epsilon"} for r in csv.DictReader(fh)]
        values = {
            "train": _summary(rows),
            "updates": int(result.updates),
            "weights_sum": float(weights.double().sum()),
            "weights_abs_sum": float(weights.double().abs().sum()),
        }
        if greedy_eval:  # the greedy policy's argmax can flip under another CPU's rounding: same-CPU only
            values["greedy"] = _summary(evaluate(config, policy, 8, seed=99).rows)
    return values


def portable_values() -> dict[str, Any]:
    """The values that another CPU reproduces to a tolerance (see the module docstring)."""
    base = with_overrides(SkylaneConfig(), SHORT)
    rules = {
        name: _summary(evaluate(base, make_policy(name, base, seed=5), EVAL_EPISODES, seed=5).rows)
        for name in ("sdb", "a3@vmax")
    }
    random_actions = with_overrides(
        base, {"agent.dqn.eps_start": 1.0, "agent.dqn.eps_end": 1.0, "agent.algo": "bddqn"}
    )
    return {"rules": rules, "bddqn_random_actions": _training(random_actions, 15, greedy_eval=False)}


def same_cpu_values() -> dict[str, Any]:
    base = with_overrides(SkylaneConfig(), {**SHORT, "agent.algo": "bdqn", "agent.dqn.eps_fraction": 0.5})
    return {"bdqn_epsilon_greedy": _training(base, 20, greedy_eval=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--portable-only", action="store_true", help="skip the same-CPU training run")
    args = parser.parse_args()
    torch.set_num_threads(1)
    values = {"portable": portable_values()}
    if not args.portable_only:
        values["same_cpu"] = same_cpu_values()
    args.out.write_text(json.dumps(values, indent=2, sort_keys=True) + "\n")
    print(f"{args.out}: {json.dumps(values)[:200]}...")


if __name__ == "__main__":
    main()
