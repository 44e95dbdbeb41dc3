"""The claims table (skylane.paper.report): verdict rules on synthetic intervals and data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from experiments_fakes import fake_run
from skylane.experiments.grid import Cell
from skylane.experiments.results import Results, SeedValues
from skylane.experiments.stats import Interval
from skylane.paper.budget import Budget
from skylane.paper.report import (
    FAILS,
    HOLDS,
    INCONCLUSIVE,
    MIN_SEEDS,
    combine,
    derived_interval,
    evaluate_claims,
    render_report,
    verdict_below,
    verdict_matches,
    verdict_positive,
    verdict_within,
)
from skylane.paper.reproduce import reproduce_cells


def iv(point, lo, hi, n=5):
    return Interval(point, lo, hi, n)


@pytest.mark.parametrize(
    "ci, expected",
    [
        (iv(1, 0.1, 2), HOLDS),
        (iv(-1, -2, -0.1), FAILS),
        (iv(0, 0, 0), FAILS),
        (iv(0.5, -0.1, 1), INCONCLUSIVE),
        (iv(1, 0.1, 2, n=MIN_SEEDS - 1), INCONCLUSIVE),
        (iv(np.nan, np.nan, np.nan), INCONCLUSIVE),
    ],
)
def test_direction_rule(ci, expected):
    assert verdict_positive(ci) == expected


def test_bound_band_and_magnitude_rules():
    assert verdict_below(iv(0.005, 0.004, 0.009), 0.01) == HOLDS
    assert verdict_below(iv(0.02, 0.01, 0.03), 0.01) == FAILS  # lower end at the bound: not below it
    assert verdict_below(iv(0.009, 0.005, 0.012), 0.01) == INCONCLUSIVE
    assert verdict_within(iv(0.0, -0.03, 0.04), -0.05, 0.05) == HOLDS
    assert verdict_within(iv(0.2, 0.1, 0.3), -0.05, 0.05) == FAILS
    assert verdict_within(iv(0.05, 0.0, 0.1), -0.05, 0.05) == INCONCLUSIVE
    assert verdict_matches(iv(0.15, 0.1, 0.2), 0.167) == HOLDS
    assert (
        verdict_matches(iv(0.30, 0.25, 0.35), 0.167) == FAILS
    )  # a bigger gain than the paper's is not its number
    assert verdict_matches(iv(0.1, -0.1, 0.3), 0.167) == INCONCLUSIVE  # contains the paper's value and 0
    assert combine([HOLDS, HOLDS]) == HOLDS
    assert combine([HOLDS, INCONCLUSIVE]) == INCONCLUSIVE
    assert combine([INCONCLUSIVE, FAILS, HOLDS]) == FAILS
    assert combine([]) == INCONCLUSIVE


def _group(values):
    return SeedValues(np.arange(len(values)), np.asarray(values, dtype=float))


def test_derived_interval_on_synthetic_groups():
    a = _group([10.0, 10.2, 9.9, 10.1, 10.0])
    b = _group([8.0, 8.1, 7.9, 8.2, 8.0])
    # IQM of a = mean(10.0, 10.0, 10.1) = 10.0333, of b = mean(8.0, 8.0, 8.1) = 8.0333 -> difference 2.0
    ci = derived_interval(np.subtract, [a, b])
    assert ci.point == pytest.approx(2.0) and ci.n == 5
    assert 1.5 < ci.lo <= 2.0 <= ci.hi < 2.5
    assert verdict_positive(ci) == HOLDS
    assert verdict_positive(derived_interval(np.subtract, [b, a])) == FAILS
    noisy = _group([11.0, 7.0, 12.0, 6.5, 9.0])
    assert verdict_positive(derived_interval(np.subtract, [noisy, b])) == INCONCLUSIVE
    assert derived_interval(np.subtract, [a, _group([])]).n == 0  # a missing group: no data, inconclusive


def _fake_results(seeds: int, tmp_path: Path) -> Results:
    budget = Budget("t", episodes=20, seeds=seeds, eval_episodes=4, smooth_window=5)
    train, evals = [], []
    for cell in reproduce_cells(budget):
        work = tmp_path / "cells" / cell.key / "work"
        work.mkdir(parents=True)
        run = fake_run(cell, work)
        train += [{**cell.columns(), "episode": i, **r} for i, r in enumerate(run.train_rows)]
        evals += [{**cell.columns(), "episode": i, **r} for i, r in enumerate(run.eval_rows)]
    return Results(train, evals)


def test_claims_on_data_with_known_trends(tmp_path):
    # experiments_fakes: BDDQN > BDQN > SDB > DDQN at every BS count, transport falls with the speed, HO rate
    # decays to 0.005 / level < 1%, no dependence on the number of BSs
    claims = evaluate_claims(_fake_results(4, tmp_path))
    verdicts = {c.number: c.verdict for c in claims}
    assert [c.number for c in claims] == [1, 2, 3, 4, 5, 6, 7]
    assert verdicts[1] == HOLDS  # 0.005 < 1%
    assert verdicts[2] == HOLDS
    assert verdicts[3] == HOLDS
    assert verdicts[4] == FAILS  # the fake's BDDQN gains 1.0 / 0.8 - 1 = 25% transport, not the paper's 16.7%
    assert [c.verdict for c in claims[4].comparisons][2] == HOLDS  # SDB flat in the BS count
    assert verdicts[5] != HOLDS  # the learned transport does not fall in the fake
    text = render_report(claims, {"command": "skylane reproduce", "budget": {"name": "t"}}, {"area": "x"}, [])
    assert text.count("\n| ") >= 7 + 2 and "**holds**" in text and "**does not hold**" in text


def test_claims_with_too_few_seeds_are_inconclusive(tmp_path):
    claims = evaluate_claims(_fake_results(2, tmp_path))
    assert {c.verdict for c in claims} == {INCONCLUSIVE}


def test_claims_without_data_are_inconclusive():
    claims = evaluate_claims(Results([], []))
    assert len(claims) == 7 and {c.verdict for c in claims} == {INCONCLUSIVE}


def test_cell_columns_are_the_tidy_keys():
    cell = Cell("sdb", 10.0, 15, 2, 0, 3)
    assert cell.columns() == {"cell": cell.key, "algo": "sdb", "target_speed": 10.0, "n_bs": 15, "seed": 2}


def _row(algo, seed, episode, n_bs=15, v=10.0, **metrics):
    return {"algo": algo, "target_speed": v, "n_bs": n_bs, "seed": seed, "episode": episode, **metrics}


def test_bound_values_use_own_trajectories_or_the_proxy_in_the_same_episodes():
    evals = [
        _row(
            "a3@vmax",
            s,
            e,
            comm_return=4.0,
            comm_oracle=8.0 + e,
            comm_optimality=4.0 / (8.0 + e),
            min_ho_rate=0.05,
        )
        for s in range(3)
        for e in range(2)
    ]
    evals += [
        _row("bddqn", s, e, comm_return=2.0 + s) for s in range(3) for e in range(2)
    ]  # no bounds of its own
    evals += [
        _row("sdb", s, e, comm_return=3.0, comm_oracle=10.0, comm_optimality=0.3)
        for s in range(3)
        for e in (0, 1)
    ]
    train = [_row("bddqn", s, 0, comm_return=1.0) for s in range(3)]
    results = Results(train, evals)
    share, source = results.bound_values("comm_optimality", "bddqn", 10.0, 15)
    assert source == "a3@vmax"
    # per episode: BDDQN's comm return over A3@vmax's optimum in that episode, then the mean over episodes
    np.testing.assert_allclose(share.values, [np.mean([(2.0 + s) / 8.0, (2.0 + s) / 9.0]) for s in range(3)])
    floor, source = results.bound_values("min_ho_rate", "bddqn", 10.0, 15)
    assert source == "a3@vmax" and floor.values.tolist() == [0.05] * 3
    own, source = results.bound_values("comm_optimality", "sdb", 10.0, 15)
    assert source == "own" and own.values.tolist() == [0.3] * 3


def test_feasibility_names_a_claim_the_model_rules_out():
    from skylane.paper.feasibility import feasibility

    evals, train = [], []
    for s in range(4):
        for n in (5, 15, 25):
            # a floor of 5% at the learned agents' speed; an optimum falling with the BS count
            evals.append(
                _row("a3@vmax", s, 0, n, comm_return=20.0 / n, comm_oracle=25.0 / n, min_ho_rate=0.05)
            )
            evals.append(_row("sdb", s, 0, n, comm_return=15.0 / n, ho_rate=0.2, comm_oracle=30.0 / n))
            evals.append(_row("bddqn", s, 0, n, comm_return=10.0 / n, ho_rate=0.3, mean_speed=19.8))
            train.append(_row("bddqn", s, 0, n, ho_rate=0.3))
        evals.append(_row("a3@vmax", s, 0, 15, 20.0, min_ho_rate=0.05, transport_return=39.9))
        evals.append(_row("bddqn", s, 0, 15, 20.0, ho_rate=0.3))
        train.append(_row("bddqn", s, 0, 15, 20.0, ho_rate=0.3))
    lines = {f.number: f for f in feasibility(Results(train, evals), (5, 15, 25))}
    assert lines[1].verdict == "infeasible for any policy at the learned agents' speed"
    assert "a3@vmax trajectories" in lines[1].why and "5%" in lines[1].why
    assert lines[6].verdict == "infeasible at the optimum"
    assert (
        lines[3].verdict == "feasible"
    )  # the oracle at v_max beats SDB's comm return, the floor its HO rate
    assert set(lines) == set(range(1, 8)) and all(f.why for f in lines.values())


def test_the_scenario_names_what_a_variant_changed_and_nothing_for_the_defaults():
    from skylane.config import SkylaneConfig, with_overrides
    from skylane.paper.report import _scenario

    assert "changed from the defaults" not in _scenario(SkylaneConfig().to_dict())
    split = {"agent.dqn.branch_rewards": "split", "agent.dqn.value_streams": "per_branch"}
    base = with_overrides(
        SkylaneConfig(), {"reward.comm_scale": 30.0, "association.candidate_order": "stable"}
    )
    row = _scenario(base.to_dict())["changed from the defaults"]
    assert row == "association.candidate_order = stable, reward.comm_scale = 30.0"
    row = _scenario(with_overrides(base, split).to_dict())["changed from the defaults"]
    assert "agent.dqn.branch_rewards = split, agent.dqn.value_streams = per_branch" in row
    assert row.endswith(
        "DDQN, which has no branches, learns the summed reward with one value and reward.comm_scale = 1"
    )
