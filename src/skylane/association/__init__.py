"""Handover-aware cell association (docs/MODEL.md section 4): candidates, weighted rate, quota, handovers.

The heart of the paper's communication side. Everything here works on a batch [n_envs, n_uavs, ...] and compiles
with numba: the per-UAV loops are short (n_uavs, n_rf) and sequential by nature (the quota resolution visits UAVs in
order), which is exactly what NumPy vectorises badly and numba does well.
"""

from skylane.association.candidates import candidate_sets, order_candidates, rank_candidates, weighted_rate
from skylane.association.handover import HandoverBook
from skylane.association.quota import resolve_association, serving_load

__all__ = [
    "HandoverBook",
    "candidate_sets",
    "order_candidates",
    "rank_candidates",
    "resolve_association",
    "serving_load",
    "weighted_rate",
]
