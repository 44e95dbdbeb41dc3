"""How much the paper's reproduction and the study run: the BS axis and the budgets, each defined once.

A budget is the training episodes per learned cell, the seeds, the evaluation episodes per cell, the BS counts and,
for the reproduction's learning curves, their moving-average window. :data:`BUDGETS` holds every named one,
``BUDGETS[command][name]`` (``skylane reproduce --quick`` is ``BUDGETS["reproduce"]["quick"]``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

__all__ = ["BUDGETS", "N_BS", "N_BS_ENDS", "PAPER", "Budget"]

N_BS = (5, 10, 15, 20, 25)  # Fig. 5's BS counts (docs/MODEL.md section 9)
N_BS_ENDS = (5, 15, 25)  # Fig. 5's two ends and its middle, where the paper's comm return peaks


@dataclass(frozen=True)
class Budget:
    """How much to run: training episodes per learned cell, seeds per configuration, evaluation episodes per cell,
    the BS counts, and the moving-average window of the learning curves (None where none are drawn: the study)."""

    name: str
    episodes: int
    seeds: int
    eval_episodes: int
    smooth_window: int | None = None
    n_bs_values: tuple[int, ...] = N_BS

    def record(self) -> dict[str, Any]:
        """The budget as its results folder records it (``reproduce.json``, ``study.json``): every field that
        applies (a study's has no smooth_window)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    def changed(self, **changes: Any) -> Budget:
        """This budget with the given fields changed (a CLI override; None: keep the budget's), named
        "<name> (modified)" where anything changes."""
        changes = {k: v for k, v in changes.items() if v is not None}
        if not changes:
            return self
        return dataclasses.replace(self, name=f"{self.name} (modified)", **changes)


# The paper's budget (docs/MODEL.md section 9): 2000 training episodes, 5 seeds, 64 evaluation episodes.
PAPER = Budget("full", episodes=2000, seeds=5, eval_episodes=64, smooth_window=50)

BUDGETS: dict[str, dict[str, Budget]] = {
    "reproduce": {
        # Sized from measured cell times on 2 shared cores (a learned training episode costs about 0.4 s: 40 slots,
        # one gradient step each) so that the whole `reproduce --quick` (9 learned configurations and 3 SDB ones,
        # 3 seeds each) ends within 10 minutes; it keeps 3 seeds (the report's minimum for a verdict) and drops 10
        # and 20 BSs from Fig. 5 rather than seeds or episodes. Evaluation runs 32 env copies at once, so 32
        # evaluation episodes cost about as much as one.
        "quick": Budget(
            "quick", episodes=60, seeds=3, eval_episodes=32, smooth_window=10, n_bs_values=N_BS_ENDS
        ),
        "full": PAPER,
    },
    "study": {
        # a screening budget (weak evidence, about 2 min per cell with two workers)
        "quick": Budget("quick", episodes=300, seeds=2, eval_episodes=32, n_bs_values=N_BS_ENDS),
        "full": dataclasses.replace(PAPER, smooth_window=None, n_bs_values=N_BS_ENDS),
    },
}
