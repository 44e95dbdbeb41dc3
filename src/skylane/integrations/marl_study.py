"""``skylane study marl``: BenchMARL's IPPO and MAPPO trained on skylane, evaluated with skylane's own evaluation,
beside BDDQN, DDQN, A3@vmax and the oracle of a committed study (needs the ``[marl]`` extra).

One cell is one (algorithm, BS count, seed): BenchMARL trains it for a budget in env frames (one frame: one slot of
all UAVs of one env copy; the paper's budget, ``PAPER_FRAMES``, is BDDQN's 2000 training episodes x 40 slots), then
skylane.agents.evaluate runs its greedy policy on the evaluation episodes of that seed (``EVAL_SEED_OFFSET + seed``,
the episodes the committed study's cells of that seed met), with skylane.oracle's bounds on the trajectories it
flew. A cell's folder holds ``eval.csv`` (one row per episode), ``result.json`` (its summary, frames, wall times)
and BenchMARL's run folder (its CSV logs and checkpoint); a cell whose ``result.json`` is there is done, so a study
resumes where it stopped.

The comparison rows come from the committed study ``--baseline`` (default ``docs/results/full``, the paper's
channel at the paper's budget): its cells are restored from git history (skylane.experiments.archive) into a
temporary folder and reduced by skylane.experiments.results, the machinery of its own REPORT.md.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from skylane.config import SkylaneConfig, from_dict, with_overrides
from skylane.experiments.grid import EVAL_SEED_OFFSET
from skylane.experiments.results import BOUND_PROXY, Results, SeedValues
from skylane.experiments.stats import bootstrap_ci
from skylane.experiments.store import read_rows, rows_to_csv
from skylane.files import atomic_write_text
from skylane.integrations.benchmarl import (
    DISCRETE,
    EXPERIMENT_DEFAULTS,
    BenchmarlPolicy,
    experiment_config,
    make_experiment,
    skylane_task,
)

__all__ = ["BASELINE_ALGOS", "PAPER_FRAMES", "MarlCell", "run_cell", "run_study", "write_report"]

PAPER_FRAMES = 2000 * 40  # the paper's BDDQN budget: 2000 training episodes x 40 slots, each slot one frame
STUDY_ALGOS = ("ippo", "mappo")
BASELINE_ALGOS = ("bddqn", "ddqn", "a3@vmax")
TARGET_SPEED = 10.0  # the paper's Fig. 4-5 speed
# (column, evaluation metric, scale, unit): the comparison's metrics
COLUMNS = (
    ("comm optimality", "comm_optimality", 100.0, "%"),
    ("HO rate", "ho_rate", 100.0, "%"),
    ("transport return", "transport_return", 1.0, ""),
    ("collisions / UAV", "collision_rate", 1.0, ""),
)


@dataclass(frozen=True)
class MarlCell:
    """One BenchMARL run of ``algo`` on ``n_bs`` BSs from training seed ``seed``, with its evaluation."""

    algo: str
    n_bs: int
    seed: int
    frames: int
    eval_episodes: int

    @property
    def label(self) -> str:
        return f"{self.algo}-v{TARGET_SPEED:g}-bs{self.n_bs}-s{self.seed}-f{self.frames}"

    @property
    def eval_seed(self) -> int:
        return EVAL_SEED_OFFSET + self.seed

    def config(self, base: SkylaneConfig) -> SkylaneConfig:
        return with_overrides(
            base, {"bs.n_bs": self.n_bs, "uavs.target_speed": TARGET_SPEED, "seed": self.seed}
        )


def run_cell(cell: MarlCell, base: dict[str, Any], out_dir: str | Path, **experiment: Any) -> dict[str, Any]:
    """Train and evaluate one cell into ``out_dir / cell.label`` (``base``: the scenario as a dict, so that a worker
    process gets it by pickle); returns its result.json record."""
    from skylane.agents.evaluation import evaluate

    folder = Path(out_dir) / cell.label
    config = cell.config(from_dict(SkylaneConfig, base))
    start, cpu = (
        time.perf_counter(),
        time.process_time(),
    )  # CPU time too: a shared machine's wall time is noisy
    run = make_experiment(
        cell.algo, skylane_task(config), seed=cell.seed, frames=cell.frames, out_dir=folder, **experiment
    )
    run.run()
    trained, trained_cpu = time.perf_counter(), time.process_time()
    result = evaluate(config, BenchmarlPolicy.of(run), cell.eval_episodes, seed=cell.eval_seed)
    # the committed cells' columns: ``seed`` is the training seed (the evaluation seed follows from it)
    where = {"algo": cell.algo, "target_speed": TARGET_SPEED, "n_bs": cell.n_bs, "seed": cell.seed}
    rows = [{**row, **where, "eval_seed": cell.eval_seed} for row in result.rows]
    record = {
        "cell": asdict(cell),
        "frames_trained": int(run.total_frames),
        "train_s": trained - start,
        "eval_s": time.perf_counter() - trained,
        "train_cpu_s": trained_cpu - cpu,
        "eval_cpu_s": time.process_time() - trained_cpu,
        "summary": result.summary,
        "host": platform.node(),
    }
    atomic_write_text(folder / "eval.csv", rows_to_csv(rows))
    atomic_write_text(folder / "result.json", json.dumps(record, indent=1, sort_keys=True))  # last: done
    return record


def _done(out: Path, cell: MarlCell) -> dict[str, Any] | None:
    path = out / cell.label / "result.json"
    return json.loads(path.read_text()) if path.is_file() else None


def run_study(
    out: str | Path,
    *,
    algos: Sequence[str] = STUDY_ALGOS,
    n_bs: Sequence[int] = (5, 15, 25),
    seeds: int = 3,
    frames: int = PAPER_FRAMES,
    eval_episodes: int = 64,
    workers: int = 1,
    base: SkylaneConfig | None = None,
    baseline: str | Path | None = "docs/results/full",
    report_only: bool = False,
    command: str = "",
    **experiment: Any,
) -> Path:
    """Run the cells not yet done (``workers`` processes), then write ``out``/REPORT.md and summary.json; returns
    the report's path. ``report_only``: the report from the cells already there. ``experiment``: BenchMARL
    experiment fields (skylane.integrations.benchmarl.experiment_config)."""
    bad = [a for a in algos if a not in DISCRETE]
    if bad:
        raise ValueError(f"algos {bad} are invalid: allowed {', '.join(DISCRETE)}")
    if seeds < 1 or frames < 1 or eval_episodes < 1 or workers < 1 or not n_bs:
        raise ValueError(
            f"seeds = {seeds}, frames = {frames}, eval_episodes = {eval_episodes}, workers = {workers}: each must be "
            ">= 1, with at least one BS count"
        )
    experiment_config(frames, **experiment)  # a bad BenchMARL setting fails here, not in a worker
    out, base = Path(out), base or SkylaneConfig()
    cells = [MarlCell(a, b, s, frames, eval_episodes) for a in algos for b in n_bs for s in range(seeds)]
    todo = [] if report_only else [c for c in cells if _done(out, c) is None]
    start = time.perf_counter()
    if todo:
        out.mkdir(parents=True, exist_ok=True)
        if workers == 1:
            for cell in todo:
                run_cell(cell, base.to_dict(), out, **experiment)
        else:  # spawn: torch and numba in forked children are not safe
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
                jobs = [pool.submit(run_cell, c, base.to_dict(), out, **experiment) for c in todo]
                for job in jobs:
                    job.result()
    records = [r for r in (_done(out, c) for c in cells) if r is not None]
    if not records:
        raise ValueError(f"{out} holds no finished cell of this study: run it without --report-only first")
    settings = {**EXPERIMENT_DEFAULTS, **experiment}
    return write_report(out, cells, records, baseline, command, time.perf_counter() - start, settings)


def _interval(values: np.ndarray, scale: float, unit: str) -> str:
    values = values[np.isfinite(values)]
    if not len(values):
        return "—"
    return bootstrap_ci(values).format(scale=scale, unit=unit)


def _baseline(baseline: str | Path | None) -> tuple[Results | None, str]:
    """The committed study's cells as Results, restored from git history into a temporary folder, and what was
    taken (or why nothing was)."""
    if baseline is None:
        return None, "no baseline study given"
    from skylane.experiments.archive import ArchiveError, restore

    folder = Path(baseline)
    try:
        with tempfile.TemporaryDirectory(prefix="skylane-marl-") as tmp:
            restored = restore(folder, Path(tmp) / "study")
            rows = [row for path in sorted(restored.out.glob("cells/*/eval.csv*")) for row in read_rows(path)]
    except (ArchiveError, OSError, ValueError) as err:
        return None, f"{folder} could not be restored ({err})"
    return Results([], rows), f"`{folder}` (its cells restored from commit {restored.commit[:12]})"


def write_report(
    out: Path,
    cells: Sequence[MarlCell],
    records: Sequence[dict[str, Any]],
    baseline: str | Path | None,
    command: str,
    wall_s: float,
    settings: dict[str, Any] | None = None,
) -> Path:
    """REPORT.md and summary.json of the finished cells ``records`` beside the baseline study's rows."""
    results, source = _baseline(baseline)
    n_bs = sorted({c.n_bs for c in cells})
    algos = list(dict.fromkeys(c.algo for c in cells))
    eval_rows = [row for r in records for row in read_rows(out / MarlCell(**r["cell"]).label / "eval.csv")]
    ours = Results([], eval_rows)
    table, summary = [], {"cells": len(records), "of": len(cells), "frames": cells[0].frames, "rows": []}
    header = "| algorithm | BSs | seeds | " + " | ".join(c[0] for c in COLUMNS) + " |"
    table += [header, "|" + "---|" * (3 + len(COLUMNS))]

    def add(name: str, b: int, per_metric: dict[str, SeedValues], note: str = "") -> None:
        seeds = max((len(v.seeds) for v in per_metric.values()), default=0)
        if not seeds:
            return
        cols = [
            _interval(per_metric[m].values, scale, unit) if m in per_metric else "—"
            for _, m, scale, unit in COLUMNS
        ]
        table.append(f"| {name}{note} | {b} | {seeds} | " + " | ".join(cols) + " |")
        summary["rows"].append(
            {
                "algo": name,
                "n_bs": b,
                "seeds": seeds,
                **{m: per_metric[m].values.tolist() for m in per_metric},
            }
        )

    for b in n_bs:
        for algo in algos:
            add(algo, b, {m: ours.eval_values(m, algo, TARGET_SPEED, b) for _, m, _, _ in COLUMNS})
        if results is None:
            continue
        for algo in BASELINE_ALGOS:
            metrics = {m: results.eval_values(m, algo, TARGET_SPEED, b) for _, m, _, _ in COLUMNS}
            proxy = not len(metrics["comm_optimality"].seeds) and algo != BOUND_PROXY
            if proxy:  # a learned cell evaluated before the bounds: as Results.bound_values takes it
                metrics["comm_optimality"] = results.episode_optimality(algo, TARGET_SPEED, b)
            add(algo, b, metrics, " †" if proxy else "")
        floor = results.eval_values("min_ho_rate", BOUND_PROXY, TARGET_SPEED, b)
        add(
            "oracle",
            b,
            {"comm_optimality": SeedValues(floor.seeds, np.ones(len(floor.seeds))), "ho_rate": floor},
        )
    times, cpu = (
        np.array([r["train_s"] for r in records]),
        np.array([r.get("train_cpu_s", np.nan) for r in records]),
    )
    lines = [
        "# IPPO and MAPPO (BenchMARL) on skylane, beside the paper's learners and rules",
        "",
        f"Command: `{command}`" if command else "",
        f"{len(records)} of {len(cells)} cells, {cells[0].frames} training frames each (one frame: one slot of all "
        f"UAVs of one env copy; the paper's BDDQN budget is {PAPER_FRAMES}; BenchMARL collects whole batches: "
        f"{sorted({r['frames_trained'] for r in records})} frames trained), {cells[0].eval_episodes} evaluation "
        f"episodes per cell (greedy policy, evaluation seed {EVAL_SEED_OFFSET} + training seed); v = "
        f"{TARGET_SPEED:g} m/s. Training wall time per cell: median {np.median(times):.0f} s (CPU time "
        f"{np.nanmedian(cpu):.0f} s), total "
        f"{times.sum() / 3600:.2f} h ({platform.machine()}, {os.cpu_count()} cores); this invocation {wall_s:.0f} s.",
        "",
        "Values: IQM over seeds of each seed's mean over its evaluation episodes, 95% bootstrap CI (skylane.experiments."
        "stats). comm optimality: comm return over skylane.oracle's optimum on the trajectories the policy flew; † on "
        "A3@vmax's trajectories in the same episodes (cells evaluated before the bounds existed). The oracle row: "
        "the optimum itself (100%) and the fewest handovers that keep every UAV served (its HO rate, on A3@vmax's "
        "trajectories); it controls no transport.",
        f"Rows other than {', '.join(algos)}: {source}.",
        "",
        *table,
        "",
        "BenchMARL settings: its defaults (base_experiment.yaml, the algorithm's yaml, MLP [256, 256] actor and "
        "critic) but for "
        + ", ".join(f"{k} = {v}" for k, v in sorted((settings or EXPERIMENT_DEFAULTS).items()))
        + " (gamma: the paper's, BDDQN's); MAPPO's critic and the mixer of value-decomposition methods take `state` "
        "(every UAV's observation stacked).",
        "",
    ]
    atomic_write_text(out / "REPORT.md", "\n".join(lines))
    summary.update(command=command, baseline=source, train_s=times.tolist(), train_cpu_s=cpu.tolist())
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, sort_keys=True, allow_nan=True))
    return out / "REPORT.md"
