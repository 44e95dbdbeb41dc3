"""The cost of skylane.oracle's bounds in an evaluation, for ``skylane bench``."""

from __future__ import annotations

import time

__all__ = ["measure_oracle"]


def measure_oracle(episodes: int = 64, repeats: int = 15) -> dict[str, float]:
    """The cost of skylane.oracle's bounds in an evaluation: ``episodes`` A3@vmax evaluation episodes (15 BSs, the
    cheapest policy to run, so the largest share) with and without the bounds, alternated so that both see the same
    machine, best of ``repeats`` each; ``oracle_eval_fraction`` = the extra time / the plain evaluation."""
    from skylane.agents.evaluation import evaluate
    from skylane.baselines import make_policy
    from skylane.config import SkylaneConfig

    config = SkylaneConfig()
    evaluate(config, make_policy("a3@vmax"), 1, seed=0)  # compile outside the measurement
    times: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(repeats):
        for bounds in (False, True):
            start = time.perf_counter()
            evaluate(config, make_policy("a3@vmax"), episodes, seed=0, bounds=bounds)
            times[bounds].append(time.perf_counter() - start)
    plain, with_bounds = min(times[False]), min(times[True])
    return {
        "eval_64_episodes_s": plain,
        "eval_64_episodes_with_oracle_s": with_bounds,
        "oracle_eval_fraction": (with_bounds - plain) / plain,
    }
