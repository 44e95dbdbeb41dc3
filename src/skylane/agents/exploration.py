"""Epsilon-greedy exploration for branching agents (docs/MODEL.md section 7; the paper's Algorithm 1).

Each branch explores on its own coin (the BDQ paper's independent per-branch exploration): with probability
epsilon a branch's sub-action is replaced by a uniformly random *unmasked* one. For DDQN the single joint
branch has a single coin, and a random valid joint action is a random valid (transport, comm) pair.
"""

from __future__ import annotations

import numpy as np

__all__ = ["epsilon_greedy", "linear_epsilon", "random_valid"]


def linear_epsilon(step: int, total_steps: int, eps_start: float, eps_end: float, fraction: float) -> float:
    """Epsilon decaying linearly from ``eps_start`` to ``eps_end`` over the first ``fraction * total_steps``
    steps, then constant (CleanRL's linear_schedule)."""
    duration = fraction * total_steps
    if duration <= 0:
        return eps_end
    return eps_start + (eps_end - eps_start) * min(1.0, step / duration)


def random_valid(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniformly random True index per row of ``mask`` [N, n] -> int64 [N].

    Draws exactly N uniforms whatever the mask, so the generator's stream does not depend on the masks seen.
    A row with no True entry gives 0 (never the case for masks from ActionLayout.branch_masks; index 0 exists
    in every branch, whereas a padded row made all-True could pick a padding index).
    """
    counts = mask.sum(axis=1)
    k = np.minimum((rng.random(mask.shape[0]) * counts).astype(np.int64), counts - 1)
    # The k-th True entry of each row: the first column where the running count of True entries exceeds k.
    return np.argmax(np.cumsum(mask, axis=1) > k[:, None], axis=1).astype(np.int64)


def epsilon_greedy(
    greedy: np.ndarray, masks: np.ndarray, epsilon: float, rng: np.random.Generator
) -> np.ndarray:
    """Branch sub-actions [N, D]: ``greedy`` [N, D] with each entry replaced, on its own coin of probability
    ``epsilon``, by a random unmasked sub-action of its branch (``masks`` bool [N, D, width], padding False).

    The random draws are made for every entry (2 D N uniforms per call), so the stream consumed, and hence
    every later draw, is the same whatever epsilon is.
    """
    n, d = greedy.shape
    explore = rng.random((n, d)) < epsilon
    randoms = np.stack([random_valid(masks[:, i], rng) for i in range(d)], axis=1)
    return np.where(explore, randoms, greedy).astype(np.int64)
