"""The spatial channel's goal, cell by cell: each learned cell of a study against the same seed's references.

A learned cell (variant, BS count, seed) meets the goal where its comm optimality is at least the best causal rule's
plus 2 points (A3 with its offset, TTT and L3 filter tuned on the same channel: ``--rule``) and at least the planner's
with one slot of exact foresight, its HO rate is below A3@vmax's (the study's own a3@vmax cell of that seed), its
transport return is at least 39.5 and its collisions at most 1 % of UAVs. The references come from the diagnostics'
per-seed JSON rows, on the study's evaluation episodes (the same seeds and episodes as every cell):

    skylane diagnose rule-ceiling --config CHANNEL --offset 4 --ttt-s 0 --k 0 --json rules.json
    skylane diagnose foresight --config CHANNEL --horizons 1 --json foresight.json
    python tools/spatial_goal.py STUDY_DIR rules.json foresight.json [--rule NAME] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from skylane.files import atomic_write_text, read_json


def references(
    rules: list[dict], foresight: list[dict], rule: str
) -> dict[tuple[int, int], dict[str, float]]:
    """(n_bs, seed) -> the tuned rule's comm optimality and the one-slot planner's, from the diagnostics' rows."""
    out: dict[tuple[int, int], dict[str, float]] = {}
    for row in rules:
        if row["rule"] == rule:
            for seed, value in enumerate(row["per_seed"]["comm_optimality"]):
                out.setdefault((row["n_bs"], seed), {})["rule"] = value
    for row in foresight:
        for seed, value in enumerate(row["per_seed"]["optimality_h1"]):
            out.setdefault((row["n_bs"], seed), {})["planner_h1"] = value
    return out


def judge(study: Path, refs: dict[tuple[int, int], dict[str, float]]) -> list[dict]:
    """Every learned cell of ``study`` with its marks (a missing reference fails its mark)."""
    cells = {}
    for path in sorted((study / "cells").glob("*/result.json")):
        record = read_json(path)
        cells[record["label"]] = record["summary"]
    rows = []
    for label, s in cells.items():
        parts = label.rsplit("-", 4)  # a learned cell: variant-learner-v10-bsN-sK; a rule's has no variant
        if len(parts) < 5 or parts[1] not in ("bddqn", "bdqn", "ddqn"):
            continue
        variant, learner, _speed, bs, seed_name = parts
        n_bs, seed = int(bs[2:]), int(seed_name[1:])
        ref = refs.get((n_bs, seed), {})
        a3 = cells.get(f"a3@vmax-{_speed}-{bs}-{seed_name}")
        marks = {
            "rule + 2": "rule" in ref and s["comm_optimality"] >= ref["rule"] + 0.02,
            "planner h = 1": "planner_h1" in ref and s["comm_optimality"] >= ref["planner_h1"],
            "HO < A3@vmax": a3 is not None and s["ho_rate"] < a3["ho_rate"],
            "transport >= 39.5": s["transport_return"] >= 39.5,
            "collisions <= 1 %": s["collision_rate"] <= 0.01,
        }
        rows.append({"variant": variant, "learner": learner, "n_bs": n_bs, "seed": seed,
                     "comm_optimality": s["comm_optimality"], "rule": ref.get("rule"),
                     "planner_h1": ref.get("planner_h1"), "ho_rate": s["ho_rate"],
                     "a3_vmax_ho_rate": a3 and a3["ho_rate"], "transport_return": s["transport_return"],
                     "collision_rate": s["collision_rate"], "marks": marks, "met": all(marks.values())})  # fmt: skip
    return sorted(rows, key=lambda r: (r["variant"], r["learner"], r["n_bs"], r["seed"]))


def table(rows: list[dict]) -> str:
    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{100 * x:.1f} %"

    lines = [
        "| variant | learner | BSs | seed | comm optimality | tuned rule + 2 | planner h = 1 | HO rate / A3@vmax's "
        "| transport | collisions | every mark |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        m = {k: "" if v else " **x**" for k, v in r["marks"].items()}
        rule = None if r["rule"] is None else r["rule"] + 0.02
        lines.append(
            f"| {r['variant']} | {r['learner']} | {r['n_bs']} | {r['seed']} | {pct(r['comm_optimality'])} "
            f"| {pct(rule)}{m['rule + 2']} | {pct(r['planner_h1'])}{m['planner h = 1']} "
            f"| {pct(r['ho_rate'])} / {pct(r['a3_vmax_ho_rate'])}{m['HO < A3@vmax']} "
            f"| {r['transport_return']:.2f}{m['transport >= 39.5']} | {pct(r['collision_rate'])}"
            f"{m['collisions <= 1 %']} | {'yes' if r['met'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("study", type=Path)
    parser.add_argument("rules", type=Path, help="skylane diagnose rule-ceiling --json rows")
    parser.add_argument("foresight", type=Path, help="skylane diagnose foresight --json rows (with h = 1)")
    parser.add_argument("--rule", default="a3(off=4,ttt=0s,k=0)@vmax", help="the tuned causal rule's name")
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = parser.parse_args(argv)
    refs = references(read_json(args.rules), read_json(args.foresight), args.rule)
    rows = judge(args.study, refs)
    print(table(rows), end="")
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
