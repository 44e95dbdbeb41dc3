"""What the model allows, claim by claim: skylane.oracle's bounds set beside the paper's claims.

A claim can fail because the model rules it out (no policy could show it) or because the learner falls short of what
the model allows. The evaluations carry the bounds of every policy on its own trajectories (``comm_oracle``, the best
comm return of any association; ``comm_optimality``, the policy's share of it; ``min_ho_rate``, the fewest handovers
that keep every UAV served), or for a learned agent evaluated before the bounds existed, on A3@vmax's trajectories in
the same episodes (results.BOUND_PROXY: the autopilot at v_max, the learned agents' speed). This module turns them
into one line per claim: is the claim feasible in this model, and why it holds or fails, in numbers.

Every number is an IQM over seeds with its 95% bootstrap interval, as in the claims table.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from skylane.experiments.results import BOUND_PROXY, Results, SeedValues
from skylane.experiments.stats import Interval, derived_interval
from skylane.paper.budget import N_BS

__all__ = ["Feasibility", "feasibility"]

FEASIBLE, INFEASIBLE, UNDETERMINED = "feasible", "infeasible", "undetermined at this budget"


@dataclass(frozen=True)
class Feasibility:
    """``verdict``: can any policy show the claim in this model (feasible / infeasible / a qualified phrase);
    ``why``: the evidence, in numbers."""

    number: int
    verdict: str
    why: str


def _ci(fn: Callable[..., np.ndarray], groups: Sequence[SeedValues]) -> Interval:
    return derived_interval(fn, groups)


def _fmt(ci: Interval, scale: float = 1.0, unit: str = "") -> str:
    return ci.format(scale, 3, unit) if ci.n else "n/a (no data)"


def _pct(ci: Interval) -> str:
    return _fmt(ci, 100.0, "%")


def _one(values: SeedValues) -> Interval:
    return _ci(lambda a: a, [values])


def _below(ci: Interval, bound: float) -> str:
    """FEASIBLE if the whole interval is below ``bound``, INFEASIBLE if it is at or above it."""
    if not ci.n or not np.isfinite(ci.point):
        return UNDETERMINED
    if ci.hi < bound:
        return FEASIBLE
    if ci.lo >= bound:
        return INFEASIBLE
    return UNDETERMINED


def _on(source: str) -> str:
    return (
        "its own trajectories" if source == "own" else f"{source} trajectories (the same speed and episodes)"
    )


def feasibility(results: Results, n_bs_values: Sequence[int] = N_BS) -> list[Feasibility]:
    """One :class:`Feasibility` per claim of skylane.paper.report.evaluate_claims."""
    ev, bound, late = results.eval_values, results.bound_values, results.late_train_values
    out: list[Feasibility] = []

    # 1. BDDQN's HO rate below 1%: the HO-rate floor on its trajectories is a floor for every policy
    verdicts, parts = [], []
    for v in (10.0, 20.0):
        floor, source = bound("min_ho_rate", "bddqn", v, 15)
        ci = _one(floor)
        verdicts.append(_below(ci, 0.01))
        parts.append(
            f"v={v:g}: the fewest handovers that keep every UAV served, on {_on(source)}, are {_pct(ci)} of the "
            f"slots (BDDQN: {_pct(_one(ev('ho_rate', 'bddqn', v, 15)))} greedy, "
            f"{_pct(_one(late('ho_rate', 'bddqn', v, 15)))} in late training)"
        )
    verdict = (
        INFEASIBLE
        if INFEASIBLE in verdicts
        else FEASIBLE
        if all(x == FEASIBLE for x in verdicts)
        else (UNDETERMINED)
    )
    if verdict == INFEASIBLE:
        verdict = "infeasible for any policy at the learned agents' speed"
    out.append(Feasibility(1, verdict, "; ".join(parts) + ". Above the floor, the excess is the policy's."))

    # 2. transport falls as v rises: in this model v sets only the spawn speed and spacing
    speeds = [_one(ev("mean_speed", "bddqn", v, 15)) for v in (10.0, 20.0)]
    vmax = [_one(ev("transport_return", BOUND_PROXY, v, 15)) for v in (10.0, 20.0)]
    out.append(
        Feasibility(
            2,
            "not implied by the model",
            "the target speed v sets only the UAVs' spawn speed and spacing; no UAV is held to it, so the transport "
            "optimum (v_max without a collision, 40 per episode) is the same at every v. Flying at v_max, A3@vmax "
            f"earns {_fmt(vmax[0])} at v=10 and {_fmt(vmax[1])} at v=20; BDDQN flies at {_fmt(speeds[0])} m/s at "
            f"v=10 and {_fmt(speeds[1])} m/s at v=20",
        )
    )

    # 3 and 4. BDDQN / BDQN vs SDB at v = 10: what a policy at the learned agents' speed could reach
    sdb_comm, sdb_ho = ev("comm_return", "sdb", 10.0, 15), ev("ho_rate", "sdb", 10.0, 15)
    oracle_vmax, _ = bound("comm_oracle", BOUND_PROXY, 10.0, 15)
    oracle_sdb, _ = bound("comm_oracle", "sdb", 10.0, 15)
    floor_vmax, _ = bound("min_ho_rate", BOUND_PROXY, 10.0, 15)
    comm_room = _ci(lambda o, c: (o - c) / np.abs(c), [oracle_vmax, sdb_comm])
    comm_room_sdb = _ci(lambda o, c: (o - c) / np.abs(c), [oracle_sdb, sdb_comm])
    ho_room = _ci(lambda f, h: (h - f) / np.abs(h), [floor_vmax, sdb_ho])
    tran_room = _ci(lambda t: (40.0 - t) / np.abs(t), [ev("transport_return", "sdb", 10.0, 15)])
    shares = []
    for algo, name in (("bdqn", "BDQN"), ("bddqn", "BDDQN"), ("ddqn", "DDQN"), ("sdb", "SDB"), ("a3", "A3"),
                       (BOUND_PROXY, "A3@vmax")):  # fmt: skip
        share, source = bound("comm_optimality", algo, 10.0, 15)
        shares.append(
            f"{name} {_pct(_one(share))}" + ("" if source == "own" else f" (on {source} trajectories)")
        )
    both = comm_room.lo > 0 and ho_room.lo > 0
    out.append(
        Feasibility(
            3,
            FEASIBLE if both else UNDETERMINED,
            f"at v_max the oracle's association beats SDB's comm return by {_pct(comm_room)} and the HO-rate floor "
            f"lies {_pct(ho_room)} below SDB's HO rate, so a policy flying the learned agents' speed could beat SDB "
            f"on all three metrics. Share of the comm optimum at 15 BSs: {', '.join(shares)}: the comm and HO "
            "shortfalls of the learned agents are the learner's",
        )
    )
    out.append(
        Feasibility(
            4,
            "feasible one metric at a time" if tran_room.lo > 0.167 else UNDETERMINED,
            f"the most any policy can gain over SDB: transport {_pct(tran_room)} (40 per episode, paper +16.7%); comm "
            f"{_pct(comm_room_sdb)} on SDB's trajectories and {_pct(comm_room)} at v_max (paper +23.4%); HO rate "
            f"{_pct(ho_room)} lower at v_max (paper 10.9%). The transport gain needs v_max, where the comm headroom "
            "is the smaller one",
        )
    )

    # 5. with more BSs the learned transport falls while SDB's stays
    tran = [_one(ev("transport_return", "bddqn", 10.0, n)) for n in (n_bs_values[0], n_bs_values[-1])]
    out.append(
        Feasibility(
            5,
            "SDB's half holds by construction; the learned half is not implied",
            "the BS layout never enters the traffic: SDB's autopilot ignores the radio, so its transport cannot "
            "change with the BSs, and the transport optimum (40) is the same at every BS count. A learned agent's "
            f"transport can only change through its observation: BDDQN {_fmt(tran[0])} at {n_bs_values[0]} BSs, "
            f"{_fmt(tran[1])} at {n_bs_values[-1]}",
        )
    )

    # 6. the comm reward peaks at 15 BSs: the optimum itself against the BS count
    others = [n for n in n_bs_values if n != 15]
    if 15 in n_bs_values and others:
        optimum = [bound("comm_oracle", BOUND_PROXY, 10.0, n)[0] for n in n_bs_values]
        peak = _ci(
            lambda y15, *ys: y15 - np.max(np.stack(ys), axis=0),
            [optimum[n_bs_values.index(15)]] + [optimum[n_bs_values.index(n)] for n in others],
        )
        values = ", ".join(f"{n}: {_fmt(_one(o))}" for n, o in zip(n_bs_values, optimum, strict=True))
        verdict = "infeasible at the optimum" if peak.hi < 0 else FEASIBLE if peak.lo > 0 else UNDETERMINED
        why = (
            f"the comm optimum on A3@vmax trajectories by BS count is {values} (15 BSs minus the best other: "
            f"{_fmt(peak)}): every added BS is one more interferer (Eq. 9), so a policy's comm return can peak at 15 "
            "BSs only by being further from the optimum at 5 and 10 BSs than at 15"
        )
    else:
        verdict, why = UNDETERMINED, "the budget has no 15-BS point with others to compare"
    out.append(Feasibility(6, verdict, why))

    # 7. HO rate with 5 BSs above that with 15: the floors at both counts
    floors = [bound("min_ho_rate", "bddqn", 10.0, n) for n in (5, 15)]
    gap = _ci(np.subtract, [floors[0][0], floors[1][0]])
    implied = "implied by the floors" if gap.lo > 0 else "not implied by the floors" if gap.hi <= 0 else ""
    out.append(
        Feasibility(
            7,
            f"{FEASIBLE} ({implied})" if implied else FEASIBLE,
            f"BDDQN's HO-rate floor on {_on(floors[0][1])} is {_pct(_one(floors[0][0]))} with 5 BSs and "
            f"{_pct(_one(floors[1][0]))} with 15 (5 minus 15: {_fmt(gap, 100.0, ' pp')}); any policy can hand over "
            "more than its floor, so the claim turns on each policy's excess over it",
        )
    )
    return out
