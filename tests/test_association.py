"""Association on hand-built cases (docs/MODEL.md section 4): candidates, Eq. 11-12 weighted rate, quota, handovers."""

from __future__ import annotations

import numpy as np
import pytest

from skylane.association import (
    HandoverBook,
    candidate_sets,
    rank_candidates,
    resolve_association,
    serving_load,
    weighted_rate,
)


def _one(values):
    return np.asarray(values, dtype=np.float64)[None, None, :]


def test_candidates_are_the_nearest_feasible_bss():
    d3d = _one([300.0, 1200.0, 100.0, 500.0, 900.0])
    sir = _one([0.0, 3.0, -20.0, -5.0, -9.0])
    flying = np.ones((1, 1), bool)
    # BS1 is beyond d_th = 1000 m, BS2 below gamma_th = -10 dB; the rest nearest first: 0 (300 m), 3 (500), 4 (900)
    assert candidate_sets(d3d, sir, flying, 2, 1000.0, -10.0).tolist() == [[[0, 3]]]
    assert candidate_sets(d3d, sir, flying, 4, 1000.0, -10.0).tolist() == [[[0, 3, 4, -1]]]
    # the thresholds are inclusive: d3D <= d_th and SIR >= gamma_th
    assert candidate_sets(d3d, sir, flying, 4, 900.0, -9.0).tolist() == [[[0, 3, 4, -1]]]
    assert candidate_sets(d3d, sir, ~flying, 4, 1000.0, -10.0).tolist() == [[[-1, -1, -1, -1]]]


def test_weighted_rate_eq_11_12_by_hand():
    rate = _one([10e6, 0.0, 0.0, 20e6])
    cand = np.array([[[0, 3, -1]]])
    load = np.array([[2, 0, 0, 0]])  # BS0 serves 2 UAVs, our UAV among them
    wr = weighted_rate(rate, cand, np.array([[0]]), load, 0.1)
    # staying on BS0: 10e6 / 2 * (1 - 0) = 5e6; moving to BS3 is a handover: 20e6 / (0 + 1) * (1 - 0.1) = 18e6
    assert wr[0, 0, 0] == pytest.approx(5e6) and wr[0, 0, 1] == pytest.approx(18e6)
    assert wr[0, 0, 2] == -np.inf
    # a disconnected UAV pays no handover penalty and counts itself into every load: 10e6 / 3, 20e6 / 1
    wr = weighted_rate(rate, cand, np.array([[-1]]), load, 0.1)
    assert wr[0, 0, :2].tolist() == pytest.approx([10e6 / 3, 20e6])
    ranked, wr_sorted = rank_candidates(cand, wr)
    assert ranked.tolist() == [[[3, 0, -1]]] and wr_sorted[0, 0, 0] == pytest.approx(20e6)


def test_rank_ties_keep_the_nearest_first():
    cand = np.array([[[4, 1, 2]]])  # nearest first
    wr = np.array([[[1.0, 2.0, 1.0]]])
    assert rank_candidates(cand, wr)[0].tolist() == [[[1, 4, 2]]]


def test_full_bs_refuses_and_the_uav_takes_its_best_vacant_candidate():
    # quota 1: UAVs 0 and 1 both want BS 7; UAV 1 is served first and gets it; UAV 0 falls back to BS 2
    cand = np.array([[[7, 2, -1], [7, -1, -1]]])
    wr = _wr_of(cand)
    order = np.array([[1, 0]])
    out = resolve_association(np.array([[0, 0]]), cand, wr, order, 1, 8)
    assert out.tolist() == [[2, 7]]
    # served the other way round, UAV 1 has no vacant candidate left: disconnected (an outage)
    out = resolve_association(np.array([[0, 0]]), cand, wr, np.array([[0, 1]]), 1, 8)
    assert out.tolist() == [[7, -1]]


def _wr_of(cand):
    """WR falling with the list index (a WR-ranked list); -inf at the padding."""
    return np.where(cand >= 0, 10.0 - np.arange(cand.shape[-1]), -np.inf)


def test_the_fallback_takes_the_best_wr_vacant_candidate_whatever_the_list_order():
    # a list in another order than WR's (association.candidate_order): BS 3 has the best WR but sits at index 2
    cand = np.array([[[7, 2, 3]]])
    wr = np.array([[[1.0, 2.0, 5.0]]])
    out = resolve_association(np.array([[4]]), cand, wr, np.array([[0]]), 5, 8)  # index 4 is masked
    assert out.tolist() == [[3]]


def test_quota_of_five_refuses_a_sixth_uav():
    cand = np.tile(np.array([[3, -1]]), (6, 1))[None]
    out = resolve_association(np.zeros((1, 6), np.int64), cand, _wr_of(cand), np.arange(6)[None], 5, 4)
    assert sorted(out[0].tolist()) == [-1, 3, 3, 3, 3, 3]
    assert serving_load(out, 4).tolist() == [[0, 0, 0, 5]]


def test_masked_index_falls_back_and_dead_uavs_get_nothing():
    cand = np.array([[[5, 1, -1], [5, -1, -1]]])
    out = resolve_association(np.array([[2, -1]]), cand, _wr_of(cand), np.array([[0, 1]]), 5, 6)
    # index 2 is padding (masked): the best-WR vacant candidate, slot 0 -> BS 5; UAV 1 is not flying
    assert out.tolist() == [[5, -1]]


def test_handover_ping_pong_and_link_failure_accounting():
    book = HandoverBook.empty(1, 1)
    history = [-1, 2, 2, 3, 2, -1, 4, 5, 5, 5, 5, 4]
    handovers = []
    for t in range(1, len(history)):
        eta = book.record(np.array([[history[t - 1]]]), np.array([[history[t]]]), np.array([t]), 3)
        handovers.append(int(eta[0, 0]))
    # -1->2 first attachment: no HO; 2->3 HO; 3->2 HO back within 3 slots: ping-pong; 2->-1 link failure;
    # -1->4 re-connection: no HO; 4->5 HO; 5->4 HO back to the BS left 4 slots earlier: no ping-pong (> 3)
    assert handovers == [0, 0, 1, 1, 0, 0, 1, 0, 0, 0, 1]
    assert book.handovers[0, 0] == 4 and book.ping_pongs[0, 0] == 1 and book.link_failures[0, 0] == 1
    assert book.ho_probability(np.array([11]))[0, 0] == pytest.approx(4 / 11)
    book.reset(np.array([0]))
    assert book.handovers.sum() == 0 and book.left_bs[0, 0] == -1
