"""Epsilon-greedy exploration for branching agents (docs/MODEL.md section 7; the paper's Algorithm 1).

Each branch explores on its own coin (the BDQ paper's independent per-branch exploration): with probability
epsilon a branch's sub-action is replaced by a uniformly random *unmasked* one. For DDQN the single joint
branch has a single coin, and a random valid joint action is a random valid (transport, comm) pair.
"""

from __future__ import annotations

import numba as nb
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
    """One uniformly random True index per row of ``mask`` [..., n] -> int64 [...].

    Draws exactly one uniform per row whatever the mask (rows in C order), so the generator's stream does not
    depend on the masks seen. A row with no True entry gives 0 (never the case for masks from
    ActionLayout.branch_masks; index 0 exists in every branch, whereas a padded row made all-True could pick a
    padding index).
    """
    return _kth_valid(mask, rng.random(mask.shape[:-1]))


def _kth_valid(mask: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The True index of each row of ``mask`` [..., n] that the uniform ``u`` [...] in [0, 1) picks."""
    counts = mask.sum(axis=-1)
    k = np.minimum((u * counts).astype(np.int64), counts - 1)
    # The k-th True entry of each row: the first column where the running count of True entries exceeds k.
    return np.argmax(np.cumsum(mask, axis=-1) > k[..., None], axis=-1).astype(np.int64)


def epsilon_greedy(
    greedy: np.ndarray, masks: np.ndarray, epsilon: float, rng: np.random.Generator
) -> np.ndarray:
    """Branch sub-actions [N, D]: ``greedy`` [N, D] with each entry replaced, on its own coin of probability
    ``epsilon``, by a random unmasked sub-action of its branch (``masks`` bool [N, D, width], padding False).

    The random draws are made for every entry (2 D N uniforms per call), so the stream consumed, and hence
    every later draw, is the same whatever epsilon is: the N x D coins first, then N uniforms per branch, branch by
    branch, drawn in one call (the generator's stream is the same as that of D calls of N).
    """
    n, d = greedy.shape
    draws = rng.random(2 * n * d)
    out = np.empty((n, d), dtype=np.int64)
    _explore(greedy, masks, draws, epsilon, out)
    return out


@nb.njit(cache=True)
def _explore(
    greedy: np.ndarray, masks: np.ndarray, draws: np.ndarray, epsilon: float, out: np.ndarray
) -> None:
    """:func:`epsilon_greedy`'s choice in one compiled pass (acting pays per NumPy call more than for the work, at a
    handful of UAVs): entry (i, j) explores where its coin ``draws[i * d + j]`` < ``epsilon`` and then takes the
    k-th valid sub-action, k = int(u * count) capped at count - 1 for its uniform u = ``draws[n d + j n + i]``, as
    :func:`_kth_valid` picks it (no valid one: index 0)."""
    n, d = greedy.shape
    for i in range(n):
        for j in range(d):
            if not draws[i * d + j] < epsilon:
                out[i, j] = greedy[i, j]
                continue
            count = 0
            for w in range(masks.shape[2]):
                count += masks[i, j, w]
            k = min(np.int64(draws[n * d + j * n + i] * count), count - 1)
            out[i, j] = 0
            seen = 0
            for w in range(masks.shape[2]):
                seen += masks[i, j, w]
                if seen > k:
                    out[i, j] = w
                    break
