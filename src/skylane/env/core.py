"""The batched multi-UAV environment core: the paper's MDP over [n_envs, n_uavs] arrays.

One slot (paper section III, docs/MODEL.md sections 4-6), for every env copy at once:

1. the communication actions pick from the candidate lists the UAVs observed; the quota resolution (in a random order
   drawn each slot) gives the serving BSs; handovers, ping-pongs and link failures are counted;
2. the communication reward (Eq. 14) uses the serving link's SIR of that geometry and the HO probability xi_k(t);
3. the meta-actions are applied and the physics substeps run (highway-env semantics, skylane.traffic);
4. the transport reward (Eq. 13) uses the new speed and whether the UAV collided; a collided UAV is terminated, leaves
   the airspace and frees its BS; at ``duration`` slots the survivors are truncated;
5. the link budget is computed once at the new positions (skylane.radio), then the candidate sets, the weighted rate
   (Eqs. 11-12) and the observations.

An env copy whose UAVs are all terminated or truncated is reset within the same call (autoreset); ``StepResult``
carries both the true successor observation (``next_obs``, for replay) and the one to act on (``obs``).
Every stochastic element of env copy e draws from its own generator, seeded from ``SeedSequence(seed).spawn(E)[e]``.

Everything that changes while the batch runs is one ``CoreState`` (``core.state``): the traffic, the BS layouts,
the association, the counters, the generators and the link budget, candidates and observations of the current
geometry. The core itself holds only static parameters; ``core.cand``, ``core.serving``, ... are read-only views of
the state's fields.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import Field, dataclass, field, fields
from typing import Any, NamedTuple

import numba as nb
import numpy as np

from skylane.association import HandoverBook
from skylane.association.candidates import (
    CANDIDATE_ORDERS,
    NO_BS,
    _candidate_sets,
    _rank,
    _reorder,
    _weighted_rate,
)
from skylane.association.handover import _ho_probability, _record
from skylane.association.quota import _resolve, _serving_load
from skylane.config import SkylaneConfig
from skylane.env.observation import build_observations, observation_bounds, observation_size
from skylane.env.reward import CommSlot, comm_reward_scalar, learner_comm_reward, transport_reward_scalar
from skylane.radio import RadioParams, normalised_rate
from skylane.radio.fast import conditional_sir_forecast, link_budget_kernel
from skylane.radio.link import _NO_DRAWS, kernel_scalars, row_coefficients, spatial_flags
from skylane.radio.spatial import FIELDS, N_SINUSOIDS, WAVE_ROWS, draw_waves, field_dcor_m
from skylane.traffic import TrafficParams, TrafficState, altitude_m, spawn_envs
from skylane.traffic.engine import run_substeps
from skylane.traffic.layout import B_ACTIVE, B_AUTOPILOT, B_CRASHED, F_HEADING, F_SPEED, F_X, F_Y
from skylane.traffic.meta_actions import _apply_meta_actions

N_TRANSPORT_ACTIONS = 5  # highway-env DiscreteMetaAction: LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER
ACTION_BRANCHES = ("transport", "communication")

METRIC_KEYS = (
    "transport_return", "comm_return", "handovers", "ho_rate", "ping_pongs", "link_failures", "outage",
    "collisions", "collision_rate", "mean_speed", "mean_rate_mbps", "mean_sir_db", "length",
)  # fmt: skip


class StepResult(NamedTuple):
    obs: np.ndarray  # [E, U, D] float32: what to act on next (finished env copies already reset)
    mask: np.ndarray  # [E, U, 5 + n_rf] bool: action mask of ``obs``
    next_obs: np.ndarray  # [E, U, D]: the true successor of this step, before any reset
    next_mask: np.ndarray
    r_tran: np.ndarray  # [E, U] float32 in [0, 1]
    r_comm: (
        np.ndarray
    )  # [E, U] float32 in [0, 1]: the learner's (reward.handover_cost); the metrics count Eq. 14
    terminated: np.ndarray  # [E, U] bool: collided this slot
    truncated: np.ndarray  # [E, U] bool: time limit reached this slot
    acted: np.ndarray  # [E, U] bool: the UAV acted in this step, flying at its start (a real transition)
    episode_done: np.ndarray  # [E] bool
    episodes: list[dict[str, Any]]  # docs/MODEL.md section 8 metrics of the episodes that ended here
    serving: np.ndarray  # [E, U] int64: serving BS after this slot's association (-1: none)
    handover: np.ndarray  # [E, U] bool: eta_k(t, t+1)


@dataclass
class _Tally:
    """Per-UAV sums over the running episode of each env copy, the source of docs/MODEL.md section 8's metrics."""

    ret_tran: np.ndarray
    ret_comm: np.ndarray = field(
        metadata={"checkpoint_key": "ret_tele"}
    )  # key: the checkpoint's (skylane 0.1's)
    slots: np.ndarray
    speed: np.ndarray
    rate: np.ndarray
    sir: np.ndarray
    connected: np.ndarray
    collided: np.ndarray

    @classmethod
    def empty(cls, n_envs: int, n_uavs: int) -> _Tally:
        return cls(*(np.zeros((n_envs, n_uavs)) for _ in range(8)))

    def reset(self, envs: np.ndarray) -> None:
        for v in vars(self).values():
            v[envs] = 0.0


@nb.njit(cache=True)
def _accumulate(acted, r_tran, r_comm, speed, rate, sir, connected, collided,
                ret_tran, ret_comm, slots, speed_sum, rate_sum, sir_sum, links, collisions):  # fmt: skip
    """Add one slot [E, U] to the episode sums of ``_Tally``: one call instead of a dozen NumPy operations on
    arrays of a few elements (what a one-env view steps). Adds 0.0 where NumPy's ``np.where(..., 0.0)`` did, so
    the sums are the same to the bit."""
    for e in range(acted.shape[0]):
        for k in range(acted.shape[1]):
            served = acted[e, k] and connected[e, k]
            ret_tran[e, k] += r_tran[e, k]
            ret_comm[e, k] += r_comm[e, k]
            slots[e, k] += 1.0 if acted[e, k] else 0.0
            speed_sum[e, k] += speed[e, k] if acted[e, k] else 0.0
            rate_sum[e, k] += rate[e, k] if acted[e, k] else 0.0
            sir_sum[e, k] += sir[e, k] if served else 0.0
            links[e, k] += 1.0 if served else 0.0
            collisions[e, k] += 1.0 if collided[e, k] else 0.0


@nb.njit(cache=True)
def _action_mask(cand, mask):
    """Fill ``mask`` [E, U, 5 + n_rf] from the candidate lists [E, U, n_rf] (see AerialHighwayCore.action_mask)."""
    n_meta = mask.shape[2] - cand.shape[2]
    for e in range(cand.shape[0]):
        for k in range(cand.shape[1]):
            mask[e, k, :n_meta] = True
            for s in range(cand.shape[2]):
                mask[e, k, n_meta + s] = cand[e, k, s] != NO_BS


@nb.njit(cache=True)
def _slot_ends(
    acted, crashed_now, slot, duration, active, crashed, serving, collided, airborne, truncated, flying, done
):  # fmt: skip
    """How the slot ended for each UAV [E, U] that acted in it: collided (terminated), airborne (still in the air),
    truncated (airborne at the time limit), flying (airborne and not truncated: it acts in the next slot), and for
    each env copy whether its episode is done (``done`` [E]: no UAV flying). A collided vehicle leaves the airspace
    (``active`` [E, V]) and a collided UAV frees its BS (``serving``)."""
    for e in range(acted.shape[0]):
        done[e] = True
        for k in range(acted.shape[1]):
            collided[e, k] = crashed_now[e, k] and acted[e, k]
            airborne[e, k] = acted[e, k] and not collided[e, k]
            truncated[e, k] = airborne[e, k] and slot[e] >= duration
            flying[e, k] = airborne[e, k] and not truncated[e, k]
            done[e] = done[e] and not flying[e, k]
            if not airborne[e, k]:
                serving[e, k] = NO_BS
        for j in range(active.shape[1]):
            active[e, j] = active[e, j] and not crashed[e, j]


@nb.njit(cache=True)
def _associate(choice, order, quota, cand, wr, old, slot, ping_pong_slots, book, sir_db, rate_bps,
               serving, handover, xi, connected, sir0, rate0):  # fmt: skip
    """Step 1 of the slot in one compiled call (each call costs more than its loop on one env copy): the quota
    resolution (resolve_association) into ``serving``, the slot count, the handover book's record (``handover``,
    eta) and HO probabilities ``xi``, and whether each UAV [E, U] is connected, with the SIR and rate of its
    serving link (BS 0's SIR and rate 0 for a disconnected UAV). ``book``: the HandoverBook's arrays in order."""
    _resolve(choice, cand, wr, order, quota, sir_db.shape[2], serving)
    for e in range(slot.shape[0]):
        slot[e] += 1
    handovers, ping_pongs, link_failures, left_bs, left_slot = book
    _record(old, serving, slot, ping_pong_slots, handovers, ping_pongs, link_failures, left_bs, left_slot,
            handover)  # fmt: skip
    _ho_probability(handovers, slot, xi)
    for e in range(serving.shape[0]):
        for k in range(serving.shape[1]):
            connected[e, k] = serving[e, k] != NO_BS
            i = max(serving[e, k], 0)
            sir0[e, k] = sir_db[e, k, i]
            rate0[e, k] = rate_bps[e, k, i] if connected[e, k] else 0.0


@nb.njit(cache=True)
def _fly(f, ii, b, meta, autopilot, physics, acted, slot, duration, serving, norm_rate, xi, connected, rate0, sir0,
         weights, tally, collided, airborne, truncated, flying, done, r_tran, r_comm):  # fmt: skip
    """Steps 2-4 of the slot in one compiled call: the meta-actions and the physics of the slot (``physics``: the
    packed TrafficParams, its set-points, top index, lanes and substeps), how the slot ended (``_slot_ends``), the
    rewards r_tran (Eq. 13, 0 where the UAV did not act) and r_comm (Eq. 14; ``weights``: v_min, v_max, w1, w2,
    w3) and their episode sums (``tally``: the _Tally's arrays in order). ``autopilot`` [E, U]: the UAVs it flies."""
    p, target_speeds, top_index, lanes_count, n_substeps = physics
    n_uavs = acted.shape[1]
    b[:, B_AUTOPILOT, :n_uavs] = autopilot
    _apply_meta_actions(f, ii, b, meta, p, target_speeds, top_index, lanes_count)  # in range: _split_actions
    crashed_now = np.empty((f.shape[0], f.shape[2]), dtype=np.bool_)
    run_substeps(f, ii, b, p, lanes_count, n_substeps, crashed_now, np.empty(3 * f.shape[2] + 20))
    _slot_ends(acted, crashed_now, slot, duration, b[:, B_ACTIVE], b[:, B_CRASHED], serving, collided, airborne,
               truncated, flying, done)  # fmt: skip
    v_min, v_max, w1, w2, w3 = weights
    speed = f[:, F_SPEED, :n_uavs]
    for e in range(acted.shape[0]):
        for k in range(n_uavs):
            r_tran[e, k] = (
                transport_reward_scalar(speed[e, k], collided[e, k], v_min, v_max, w1, w2)
                if acted[e, k]
                else 0.0
            )
            r_comm[e, k] = comm_reward_scalar(norm_rate[e, k], xi[e, k], connected[e, k], w3)
    ret_tran, ret_comm, slots, speed_sum, rate_sum, sir_sum, links, collisions = tally
    _accumulate(acted, r_tran, r_comm, speed, rate0, sir0, connected, collided,
                ret_tran, ret_comm, slots, speed_sum, rate_sum, sir_sum, links, collisions)  # fmt: skip


@nb.njit(cache=True)
def _observe_envs(envs, flying, f, b, z, cos_h, sin_h, bs_xy, row_coef, los_u, shadow_n, waves, radio, assoc, view,
                  serving_all, slot_all, handovers_all, d3d_all, sir_all, rate_all, cand_all, wr_all, load_all,
                  shadow_all, los_all, obs_all, mask):  # fmt: skip
    """Step 5 of the slot (and the first observation of an episode) for env copies ``envs`` in one compiled call:
    the link budget (radio.fast's kernel; ``radio``: its scalars), the candidate sets, the serving load, the WR
    ranking and the candidate order (``assoc``: d_th, gamma_th, exit hysteresis, HO penalty and the index of
    association.candidate_order), the HO probabilities and the observations (``view``: build_observations'
    scalars), written into the state's arrays (``*_all``) at those copies, then the action mask of every copy.

    ``flying`` [len(envs), U]; ``z`` [len(envs) * U] the UAVs' altitudes, ``cos_h`` / ``sin_h`` [len(envs), V] of
    every vehicle's heading and the draws [len(envs) * U, B] (shape (0, 0) where not drawn) come from NumPy, whose
    results compiled code need not reproduce to the bit. ``waves`` [E, F, 4, B, N]: every copy's spatial fields
    (radio.spatial; N = 0 without), read by the link budget of a spatial channel and by an exact radio map."""
    n, n_uavs = flying.shape
    n_bs, n_rf, n_veh = bs_xy.shape[1], cand_all.shape[2], f.shape[2]
    rows = n * n_uavs
    xyz, row_env = np.empty((3, rows)), np.empty(rows, dtype=np.int64)
    serving, slot = np.empty((n, n_uavs), dtype=np.int64), np.empty(n, dtype=np.int64)
    handovers, previous = np.empty((n, n_uavs), dtype=np.int64), np.empty((n, n_uavs, n_rf), dtype=np.int64)
    x, y, vx, vy = np.empty((n, n_veh)), np.empty((n, n_veh)), np.empty((n, n_veh)), np.empty((n, n_veh))
    active = np.empty((n, n_veh), dtype=np.bool_)
    for j in range(n):
        e = envs[j]
        slot[j] = slot_all[e]
        for k in range(n_uavs):
            r = j * n_uavs + k
            row_env[r] = e
            xyz[0, r], xyz[1, r], xyz[2, r] = f[e, F_X, k], f[e, F_Y, k], z[r]
            serving[j, k], handovers[j, k] = serving_all[e, k], handovers_all[e, k]
            # the last slot's lists, for "stable"; none at the start of an episode
            for s in range(n_rf):
                previous[j, k, s] = NO_BS if slot[j] == 0 else cand_all[e, k, s]
        for v in range(n_veh):
            x[j, v], y[j, v], active[j, v] = f[e, F_X, v], f[e, F_Y, v], b[e, B_ACTIVE, v]
            vx[j, v], vy[j, v] = f[e, F_SPEED, v] * cos_h[j, v], f[e, F_SPEED, v] * sin_h[j, v]

    (h_bs, fspl_a, los_floor, nlos_floor, excess, eta_los, eta_nlos, tx, n_el, sin_tilt, noise_mw, bw, consts,
     channel, radio_map, map_dcor) = radio  # fmt: skip
    budget = np.empty((7, rows, n_bs))  # LinkBudget's fields
    link_budget_kernel(bs_xy, h_bs, xyz, row_env, row_coef, fspl_a, los_floor, nlos_floor, excess, eta_los, eta_nlos,
                       los_u, shadow_n, waves, channel, tx, n_el, sin_tilt, noise_mw, bw, consts,
                       budget[0], budget[1], budget[2], budget[3], budget[4], budget[5], budget[6])  # fmt: skip
    d3d = budget[1].reshape((n, n_uavs, n_bs))
    sir = budget[3].reshape((n, n_uavs, n_bs))
    rate = budget[4].reshape((n, n_uavs, n_bs))
    shadow = budget[5].reshape((n, n_uavs, n_bs))
    los = budget[6].reshape((n, n_uavs, n_bs))

    d_th, gamma_th, hysteresis, ho_penalty, order = assoc
    cand, wr = np.empty((n, n_uavs, n_rf), dtype=np.int64), np.empty((n, n_uavs, n_rf))
    load = np.empty((n, n_bs), dtype=np.int64)
    _candidate_sets(d3d, sir, flying, n_rf, d_th, gamma_th, serving, hysteresis, cand)
    _serving_load(serving, n_bs, load)
    _weighted_rate(rate, cand, serving, load, ho_penalty, wr)
    _rank(cand, wr)
    if order > 0:  # CANDIDATE_ORDERS: 0 "wr" (the ranking itself), 1 "serving_first", 2 "stable"
        _reorder(cand, wr, serving, previous, order == 2)

    xi = np.empty((n, n_uavs))
    _ho_probability(handovers, slot, xi)
    centre_y, y_scale, x_range, v_range, quota, sir_lo, sir_hi, vehicles_count, trend_db, forecast_s = view
    # the SIR change of observation.sir_trend_db: since the previous slot, whose SIR the state still holds (none
    # before an episode's first slot), or, with observation.sir_forecast_s, to the SIR forecast_s ahead at the
    # UAV's present velocity on observation.radio_map's map: the mean channel (no draws, no fields: a planning tool
    # knows the mean, not the fading), or the realised spatial fields (plus a map error). iid draws are in no map.
    change = np.full((n, n_uavs, n_bs) if trend_db > 0.0 else (0, 0, 0), np.nan)
    if trend_db > 0.0 and forecast_s > 0.0:
        ahead, xyz_ahead = np.empty((7, rows, n_bs)), xyz.copy()
        for j in range(n):
            for k in range(n_uavs):
                r = j * n_uavs + k
                xyz_ahead[0, r] += vx[j, k] * forecast_s
                xyz_ahead[1, r] += vy[j, k] * forecast_s
        no_draws = np.empty((0, 0))
        link_budget_kernel(bs_xy, h_bs, xyz_ahead, row_env, row_coef, fspl_a, los_floor, nlos_floor, excess, eta_los,
                           eta_nlos, no_draws, no_draws, waves, radio_map, tx, n_el, sin_tilt, noise_mw, bw, consts,
                           ahead[0], ahead[1], ahead[2], ahead[3], ahead[4], ahead[5], ahead[6])  # fmt: skip
        sir_ahead = ahead[3]
        if (
            map_dcor[0] > 0.0
        ):  # the mean map conditioned on the present measurement (radio_map = "conditional")
            now = np.empty((7, rows, n_bs))
            link_budget_kernel(bs_xy, h_bs, xyz, row_env, row_coef, fspl_a, los_floor, nlos_floor, excess, eta_los,
                               eta_nlos, no_draws, no_draws, waves, radio_map, tx, n_el, sin_tilt, noise_mw, bw,
                               consts, now[0], now[1], now[2], now[3], now[4], now[5], now[6])  # fmt: skip
            travel = np.empty(rows)
            for j in range(n):
                for k in range(n_uavs):
                    travel[j * n_uavs + k] = np.hypot(vx[j, k], vy[j, k]) * forecast_s
            sir_ahead = np.empty((rows, n_bs))
            conditional_sir_forecast(ahead[2], now[2], budget[2], budget[6], travel, map_dcor[0], map_dcor[1],
                                     noise_mw, consts[6], sir_ahead)  # fmt: skip
        change[:] = sir_ahead.reshape((n, n_uavs, n_bs)) - sir
    elif trend_db > 0.0:
        for j in range(n):
            if slot[j] > 0:
                change[j] = sir[j] - sir_all[envs[j]]
    obs = np.empty((n, n_uavs, obs_all.shape[2]), dtype=np.float32)
    build_observations(x, y, vx, vy, active, flying, n_uavs, centre_y, y_scale, x_range, v_range, cand, sir, load,
                       quota, serving, xi, sir_lo, sir_hi, vehicles_count, trend_db, change, obs)  # fmt: skip
    for j in range(n):
        e = envs[j]
        d3d_all[e], sir_all[e], rate_all[e] = d3d[j], sir[j], rate[j]
        shadow_all[e], los_all[e] = shadow[j], los[j]
        cand_all[e], wr_all[e], load_all[e], obs_all[e] = cand[j], wr[j], load[j], obs[j]
    _action_mask(cand_all, mask)


@dataclass
class CoreState:
    """Everything that determines the future of a core's batch (one per core: ``core.state``), for E env copies,
    U UAVs, B BSs, K = n_rf candidates and D observation entries. ``get_state`` / ``set_state`` checkpoint it field
    by field: the arrays under ``"arrays"``, every other field under its own name."""

    traffic: TrafficState  # every vehicle of every copy, the U UAVs first
    bs_xy: np.ndarray  # [E, B, 2] float64: the BS layout of each copy's episode
    serving: np.ndarray  # [E, U] int64: serving BS (-1: none)
    # [E, U] bool: in the air and in its episode, so it acts in the next slot (key: the checkpoint's, skylane 0.1's)
    flying: np.ndarray = field(metadata={"checkpoint_key": "alive"})
    slot: np.ndarray  # [E] int64: slots elapsed in the running episode
    book: HandoverBook  # handover, ping-pong and link-failure counters of the running episode
    tally: _Tally  # the sums behind the episode metrics
    rngs: list[np.random.Generator]  # one per env copy; empty before the first reset
    # the link budget, candidates and WR of the current geometry: computed once per slot, used by the next step
    d3d_m: np.ndarray  # [E, U, B] float64
    sir_db: np.ndarray  # [E, U, B] float64
    rate_bps: np.ndarray  # [E, U, B] float64
    cand: np.ndarray  # [E, U, K] int64: BS indices in the comm action's order, -1 padded
    wr: np.ndarray  # [E, U, K] float64: their weighted rates (Eq. 11)
    load: np.ndarray  # [E, B] int64: UAVs each BS serves
    obs: np.ndarray = field(metadata={"checkpoint_key": "_obs"})  # [E, U, D] float32 (key: the checkpoint's)
    # the spatial channel (radio.spatial; added after the first checkpoints, which resume with these as zeros):
    # [E, F, 4, B, N] float64 the sinusoids of every BS's fields, drawn at each episode's reset (N = 0 without), and
    # the large-scale state of every link at the current geometry, [E, U, B] float64: the shadowing added to the
    # path loss (dB; 0 without) and the LoS weight of Eq. 7 (P_LoS for the mean model, else the state, 0 / 1)
    waves: np.ndarray = field(metadata={"added": True})
    shadow_db: np.ndarray = field(metadata={"added": True})
    los: np.ndarray = field(metadata={"added": True})

    @classmethod
    def empty(
        cls,
        n_envs: int,
        n_uavs: int,
        n_bs: int,
        n_rf: int,
        n_vehicles: int,
        obs_dim: int,
        n_sinusoids: int = 0,
    ) -> CoreState:
        """The state before the first reset: no vehicle in the airspace, nobody flying, no generators; the fields
        of ``n_sinusoids`` each (0: none)."""
        E, U, B = n_envs, n_uavs, n_bs
        return cls(
            traffic=TrafficState.empty(E, n_vehicles),
            bs_xy=np.zeros((E, B, 2)),
            serving=np.full((E, U), NO_BS, dtype=np.int64),
            flying=np.zeros((E, U), dtype=bool),
            slot=np.zeros(E, dtype=np.int64),
            book=HandoverBook.empty(E, U),
            tally=_Tally.empty(E, U),
            rngs=[],
            d3d_m=np.zeros((E, U, B)),
            sir_db=np.zeros((E, U, B)),
            rate_bps=np.zeros((E, U, B)),
            cand=np.full((E, U, n_rf), NO_BS, dtype=np.int64),
            wr=np.zeros((E, U, n_rf)),
            load=np.zeros((E, B), dtype=np.int64),
            obs=np.zeros((E, U, obs_dim), dtype=np.float32),
            waves=np.zeros((E, len(FIELDS), WAVE_ROWS, B, n_sinusoids)),
            shadow_db=np.zeros((E, U, B)),
            los=np.zeros((E, U, B)),
        )


class _StateField:
    """A read-only attribute of the core that reads the field of ``core.state`` of the same name (the facade:
    ``core.cand is core.state.cand``; its arrays are the state's, so writing into them writes the state)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, core: Any, owner: type | None = None) -> Any:
        return self if core is None else getattr(core.state, self.name)

    def __set__(self, core: Any, value: Any) -> None:
        raise AttributeError(f"core.{self.name} is read-only: it is core.state.{self.name}")


def _traffic_params(config: SkylaneConfig) -> TrafficParams:
    hw, uav, ep = config.highway, config.uavs, config.episode
    return TrafficParams(
        lanes_count=hw.lanes_count,
        lane_width=hw.lane_width_m,
        lane0_y=hw.lane0_y_m,
        altitude_m=hw.altitude_m,
        lane_altitudes_m=hw.lane_altitudes_m or None,
        vehicle_length=uav.length_m,
        vehicle_width=uav.width_m,
        target_speeds=uav.target_speeds,
        top_speed=uav.top_speed if uav.target_speed_mode == "cap" else None,
        simulation_frequency=ep.simulation_frequency,
        policy_frequency=ep.policy_frequency,
    )


def check_actions(actions: np.ndarray, flying: np.ndarray, action_dims: tuple[int, int]) -> np.ndarray:
    """Validate int actions [E, U, 2] of the ``flying`` [E, U] UAVs against MultiDiscrete(action_dims) -> int64.

    The error names the env copy, the UAV and the branch. Actions of UAVs that are not flying are ignored by the core,
    so they are not checked.
    """
    choice, meta = np.empty(flying.shape, dtype=np.int64), np.empty(flying.shape, dtype=np.int64)
    return _checked_split(actions, flying, action_dims, choice, meta)


def _checked_split(
    actions: np.ndarray,
    flying: np.ndarray,
    action_dims: tuple[int, int],
    choice: np.ndarray,
    meta: np.ndarray,
) -> np.ndarray:
    """check_actions' int64 actions, split into ``choice`` and ``meta`` (see ``_split_actions``)."""
    actions = np.asarray(actions)
    shape = (*flying.shape, 2)
    if actions.shape != shape:
        raise ValueError(
            f"actions have shape {actions.shape}: expected {shape} (env, UAV, [meta, candidate])"
        )
    # signed or unsigned integers (bool is kind "b"): np.issubdtype costs as much as the rest of the checks
    if actions.dtype.kind not in "iu":
        raise ValueError(
            f"actions have dtype {actions.dtype}: expected integers (meta-action, candidate index)"
        )
    # an unsigned value past int64 wraps negative: still out of range
    checked = actions.astype(np.int64, copy=False)
    bad = _split_actions(checked, flying, *action_dims, choice, meta)
    if bad >= 0:
        e, k, d = np.unravel_index(bad, shape)
        raise ValueError(
            f"{ACTION_BRANCHES[d]} action {int(actions[e, k, d])} of UAV {k} (env copy {e}) is out of range: "
            f"allowed 0..{action_dims[d] - 1}"
        )
    return checked


@nb.njit(cache=True)
def _split_actions(actions, flying, n_meta, n_rf, choice, meta):
    """The flat index into [E, U, 2] of the first out-of-range action of a flying UAV, or -1, and the split: the
    candidate index ``choice`` [E, U] and meta-action ``meta`` [E, V] (UAVs first) of each UAV flying, -1 for
    every other (and every background vehicle). One compiled pass instead of the NumPy operations that cost as
    much as a one-env step's physics."""
    meta[:] = -1
    for e in range(actions.shape[0]):
        for k in range(actions.shape[1]):
            choice[e, k] = -1
            if flying[e, k]:
                for d, n in ((0, n_meta), (1, n_rf)):
                    if not 0 <= actions[e, k, d] < n:
                        return (e * actions.shape[1] + k) * 2 + d
                choice[e, k], meta[e, k] = actions[e, k, 1], actions[e, k, 0]
    return -1


class AerialHighwayCore:
    """The batched environment: ``reset(seed)`` and ``step(actions)`` on arrays, see the module docstring.

    With ``autoreset=False`` an env copy whose episode ended keeps its final state (``obs`` is ``next_obs``), so a
    single-episode view can hand out the final observation and render the final frame; ``new_episodes()`` then does
    what the autoreset would have done, from the same generators in the same order.

    The running state is ``self.state`` (a ``CoreState``); the attributes below read its fields.
    """

    traffic = _StateField()
    bs_xy = _StateField()
    serving = _StateField()
    flying = _StateField()
    slot = _StateField()
    book = _StateField()
    tally = _StateField()
    rngs = _StateField()
    d3d_m = _StateField()
    sir_db = _StateField()
    rate_bps = _StateField()
    cand = _StateField()
    wr = _StateField()
    load = _StateField()
    waves = _StateField()
    shadow_db = _StateField()
    los = _StateField()

    def __init__(self, config: SkylaneConfig | None = None, n_envs: int = 1, autoreset: bool = True):
        self.autoreset = autoreset
        if n_envs < 1:
            raise ValueError(f"n_envs = {n_envs} is invalid: allowed >= 1")
        self.config = config = config or SkylaneConfig()
        self.n_envs, self.n_uavs = n_envs, config.uavs.n_uavs
        self.n_bs, self.n_rf = config.bs.n_bs, config.association.n_rf
        self.n_vehicles = self.n_uavs + config.uavs.n_background
        self.action_dims = (N_TRANSPORT_ACTIONS, self.n_rf)
        self.obs_dim = observation_size(config.observation.vehicles_count, self.n_rf)
        self.obs_low, self.obs_high = observation_bounds(
            config.observation.vehicles_count, self.n_rf, config.observation.sir_trend_db > 0
        )
        self.traffic_params = _traffic_params(config)
        self.radio_params = config.radio.radio_params()
        self._fixed_layout = self._initial_layout(config)

        E, U, B = n_envs, self.n_uavs, self.n_bs
        # the spatial fields: drawn for a spatial channel, or for the map error of an exact radio map
        self._draw_fields = self.radio_params.spatial or config.observation.radio_map_error_db > 0.0
        self._field_dcor_m = field_dcor_m(config.radio.scenario)
        n_sinusoids = N_SINUSOIDS if self._draw_fields else 0
        self.state = CoreState.empty(E, U, B, self.n_rf, self.n_vehicles, self.obs_dim, n_sinusoids)
        self._fixed_order = np.ascontiguousarray(np.broadcast_to(np.arange(U), (E, U)))
        self._every_env = np.arange(E)
        self._no_autopilot = np.zeros((E, U), dtype=bool)
        # the slot's arrays that never leave step(), allocated once (on one env copy, allocating them costs as much as
        # a kernel call): the split actions (choice [E, U], meta [E, V]), xi, the serving link's SIR and rate, and
        # the connected and airborne masks [E, U]
        self._scratch = (
            np.empty((E, U), dtype=np.int64), np.empty((E, self.n_vehicles), dtype=np.int64),
            *np.empty((3, E, U)), *np.empty((2, E, U), dtype=bool),
        )  # fmt: skip
        # the slot kernels' scalars, converted once (per call they would cost more than a kernel on one env copy)
        tp, rw = self.traffic_params, config.reward
        self._physics = (tp._packed, tp._target_speeds, tp._top_index, tp.lanes_count, tp.substeps_per_slot)
        self._weights = tuple(float(w) for w in (config.uavs.v_min, config.uavs.v_max, rw.w1, rw.w2, rw.w3))
        self._statics = _observe_statics(config, self.radio_params)

    @staticmethod
    def _initial_layout(config: SkylaneConfig) -> np.ndarray | None:
        if config.bs.layout == "fixed":
            return np.asarray(config.bs.positions_m, dtype=np.float64)
        if config.bs.layout == "seeded":
            return _draw_layout(np.random.default_rng(config.bs.layout_seed), config)
        return None

    # ----------------------------------------------------------------------------------------------------- reset
    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start an episode in every env copy; ``seed`` (default: config.seed) fixes all of them: one int (copy e
        draws from ``SeedSequence(seed).spawn(n_envs)[e]``) or one int per copy (copy e from
        ``SeedSequence(seed[e])``, Gymnasium's vector convention)."""
        seed = self.config.seed if seed is None else seed
        if isinstance(seed, (int, np.integer)):
            streams = np.random.SeedSequence(int(seed)).spawn(self.n_envs)
        else:
            seeds = list(seed)
            if len(seeds) != self.n_envs or not all(
                isinstance(s, (int, np.integer)) and s >= 0 for s in seeds
            ):
                raise ValueError(
                    f"seed {seed!r} is invalid: one int, or {self.n_envs} non-negative ints (one per env copy)"
                )
            streams = [np.random.SeedSequence(int(s)) for s in seeds]
        self.state.rngs = [np.random.default_rng(s) for s in streams]
        return self._start_episodes(np.arange(self.n_envs))

    def new_episodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Start the next episode of every env copy from its running generator; (obs, mask) as ``reset``."""
        if not self.state.rngs:
            return self.reset()
        return self._start_episodes(np.arange(self.n_envs))

    def _start_episodes(self, envs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._reset_envs(envs)
        state = self.state
        mask = self._observe(envs, state.flying[envs])
        return state.obs.copy(), mask

    def _observe(self, envs: np.ndarray, flying: np.ndarray) -> np.ndarray:
        """``_observe`` of env copies ``envs`` in this core's state; returns every copy's action mask."""
        return _observe(
            self.state, self.config, self.traffic_params, self.radio_params, envs, flying, self._statics
        )

    def _reset_envs(self, envs: np.ndarray) -> None:
        uav, state = self.config.uavs, self.state
        rngs = [state.rngs[e] for e in envs]
        # each copy has its own generator, so drawing every layout before every spawn keeps each stream's
        # order (layout, then vehicles) while the spawn and its checks run batched
        if self._fixed_layout is not None:
            state.bs_xy[envs] = self._fixed_layout
        else:
            for e, rng in zip(envs, rngs):
                state.bs_xy[e] = _draw_layout(rng, self.config)
        arrays = spawn_envs(
            self.traffic_params,
            rngs,
            self.n_uavs,
            uav.n_background,
            x_range=uav.spawn_x_m,
            speed=uav.target_speed,
        )
        state.traffic.write_envs(envs, arrays, self.traffic_params)
        if self._draw_fields:  # after the layout and the vehicles, so that today's draws keep their order
            for e, rng in zip(envs, rngs):
                state.waves[e] = draw_waves(rng, self.n_bs, self._field_dcor_m)
        state.serving[envs] = NO_BS
        state.flying[envs] = True
        state.slot[envs] = 0
        state.book.reset(envs)
        state.tally.reset(envs)

    # ------------------------------------------------------------------------------------------------------ step
    def step(self, actions: np.ndarray, autopilot: np.ndarray | None = None) -> StepResult:
        """Advance every env copy by one slot. ``actions`` int [E, U, 2] = (meta-action, candidate index).

        ``autopilot`` [E, U] flies UAVs with IDM + MOBIL instead of their meta-actions (skylane.traffic): bool (at
        each UAV's own set-point, the target speed it spawned with) or float (at these set-points in m/s; NaN: not
        on autopilot). None: every UAV flies its meta-actions.
        """
        state = self.state
        if not state.rngs:
            raise RuntimeError("call reset() before step()")
        choice, meta, xi, sir0, rate0, connected, airborne = self._scratch
        _checked_split(actions, state.flying, self.action_dims, choice, meta)
        E, U = self.n_envs, self.n_uavs
        cfg = self.config
        acted = state.flying.copy()

        # 1. association: quota resolution in a random order (only draws it when a BS could overflow), handovers,
        # and the serving link of the geometry the UAVs observed
        order = self._service_order()
        old, book = state.serving, state.book
        state.serving, handover = np.empty((E, U), dtype=np.int64), np.empty((E, U), dtype=bool)
        _associate(choice, order, int(cfg.association.quota), state.cand, state.wr, old, state.slot,
                   cfg.association.ping_pong_slots, (book.handovers, book.ping_pongs, book.link_failures,
                   book.left_bs, book.left_slot), state.sir_db, state.rate_bps, state.serving, handover, xi,
                   connected, sir0, rate0)  # fmt: skip
        # 2.-4. the comm reward (Eq. 14) on that link, the meta-actions and the slot's physics, terminations and
        # truncations, the transport reward (Eq. 13) and the episode sums. The metrics always count Eq. 14, whatever
        # reward.handover_cost the learner is given.
        norm_rate = normalised_rate(sir0, cfg.reward.sir_ref_db)  # in NumPy: its log2 and power, to the bit
        ends = np.empty((3, E, U), dtype=bool)
        collided, truncated, flying, done = ends[0], ends[1], ends[2], np.empty(E, dtype=bool)
        rewards = np.empty((2, E, U), dtype=np.float32)
        r_tran, r_eq14 = rewards[0], rewards[1]
        traffic, t = state.traffic, state.tally
        _fly(traffic.f, traffic.i, traffic.b, meta, self._autopilot(autopilot, acted), self._physics, acted,
             state.slot, cfg.episode.duration, state.serving, norm_rate, xi, connected, rate0, sir0, self._weights,
             (t.ret_tran, t.ret_comm, t.slots, t.speed, t.rate, t.sir, t.connected, t.collided),
             collided, airborne, truncated, flying, done, r_tran, r_eq14)  # fmt: skip
        r_comm = r_eq14
        if cfg.reward.handover_cost != "cumulative":  # the learner's own form (Eq. 14 is r_eq14 already)
            slot = CommSlot(norm_rate, connected, handover, xi)
            r_comm = np.where(acted, learner_comm_reward(slot, cfg.reward), 0.0)
        if cfg.reward.comm_scale != 1.0:  # the learner's scale (the metrics above count Eq. 14 as it is)
            r_comm = r_comm * np.asarray(cfg.reward.comm_scale, dtype=r_comm.dtype)
        terminated = collided

        # 5. link budget, candidates and observation at the new positions, of the UAVs still in the air
        next_mask = self._observe(self._every_env, airborne)
        next_obs = state.obs.copy()
        state.flying = flying

        serving = state.serving.copy()  # before any reset below
        ended = done.nonzero()[0]
        episodes = [self._episode_metrics(e) for e in ended]
        obs, mask = next_obs, next_mask
        if len(ended) and self.autoreset:
            obs, mask = self._start_episodes(ended)
        return StepResult(
            obs, mask, next_obs, next_mask, r_tran, r_comm, terminated, truncated, acted, done, episodes,
            serving, handover,
        )  # fmt: skip

    def _autopilot(self, autopilot: np.ndarray | None, acted: np.ndarray) -> np.ndarray:
        """Which UAVs [E, U] the autopilot flies this slot; float set-points become their target speeds."""
        if autopilot is None:
            return self._no_autopilot
        autopilot = np.asarray(autopilot)
        if autopilot.dtype.kind != "f":
            return autopilot.astype(bool) & acted
        on = ~np.isnan(autopilot) & acted
        target = self.state.traffic.target_speed[:, : self.n_uavs]  # a view: the assignment writes the state
        target[on] = autopilot[on]
        return on

    def _service_order(self) -> np.ndarray:
        if self.n_uavs <= self.config.association.quota:  # no BS can overflow: the order cannot matter
            return self._fixed_order
        return np.stack([rng.permutation(self.n_uavs) for rng in self.state.rngs])

    # --------------------------------------------------------------------------------------------- observation
    def observations(self) -> np.ndarray:
        """[E, U, D] float32: a copy of the current observation of every UAV (zeros for one that is done)."""
        return self.state.obs.copy()

    def action_mask(self) -> np.ndarray:
        """[E, U, 5 + n_rf] bool: every meta-action is valid; comm indices past the candidate list are masked."""
        mask = np.empty((self.n_envs, self.n_uavs, N_TRANSPORT_ACTIONS + self.n_rf), dtype=bool)
        _action_mask(self.state.cand, mask)
        return mask

    # ------------------------------------------------------------------------------------------------- metrics
    def _episode_metrics(self, e: int) -> dict[str, Any]:
        """docs/MODEL.md section 8 for env copy e's finished episode; returns are per-UAV means of the episode sums."""
        t, b = self.state.tally, self.state.book
        # every per-UAV sum in one reduction each for the floats and the counters: row by row, NumPy sums each row
        # as it sums it alone (the same pairwise order), and a mean is that sum / U
        rows = (t.ret_tran, t.ret_comm, t.slots, t.speed, t.rate, t.sir, t.connected, t.collided)
        ret_tran, ret_comm, slots, speed, rate, sir, links, collided = (
            np.stack([v[e] for v in rows]).sum(1).tolist()
        )
        rows = (b.handovers, b.ping_pongs, b.link_failures)
        handovers, ping_pongs, link_failures = np.stack([v[e] for v in rows]).sum(1).tolist()
        U, collisions = self.n_uavs, int(collided)
        return {
            "env": int(e),
            "transport_return": ret_tran / U,
            "comm_return": ret_comm / U,
            "handovers": handovers,
            "ho_rate": handovers / max(slots, 1),
            "ping_pongs": ping_pongs,
            "link_failures": link_failures,
            "outage": 1.0 - links / max(slots, 1),
            "collisions": collisions,
            "collision_rate": collisions / U,
            "mean_speed": speed / max(slots, 1),
            "mean_rate_mbps": rate / max(slots, 1) / 1e6,
            "mean_sir_db": sir / links if links else float("nan"),
            "length": int(self.state.slot[e]),
        }

    # ---------------------------------------------------------------------------------------------- checkpoint
    def get_state(self) -> dict[str, Any]:
        """Everything that determines the future of the batch, as plain NumPy / Python data (for checkpoints): the
        fields of ``self.state``, its arrays under ``"arrays"``."""
        out: dict[str, Any] = {"arrays": {}}
        for f in fields(CoreState):
            value = getattr(self.state, f.name)
            if isinstance(value, np.ndarray):
                out["arrays"][_checkpoint_key(f)] = value.copy()
            else:
                out[f.name] = _dump(value)
        return out

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from ``get_state()``'s data (of a core of the same config and n_envs)."""
        values = {}
        for f in fields(CoreState):
            current = getattr(self.state, f.name)
            if f.metadata.get("added") and _checkpoint_key(f) not in state["arrays"]:
                values[f.name] = (
                    current  # a checkpoint from before the field: its channel had no spatial state
                )
                continue
            stored = state["arrays"][_checkpoint_key(f)] if isinstance(current, np.ndarray) else state[f.name]
            values[f.name] = _load(current, stored)
        self.state = CoreState(**values)


# ---------------------------------------------------------------------------------------------------- observation
def _observe_statics(config: SkylaneConfig, radio_params: RadioParams) -> tuple[tuple, tuple, tuple]:
    """The scalars of ``_observe_envs`` (radio, assoc, view) under ``config``."""
    assoc, ob, hw = config.association, config.observation, config.highway
    h_bs, before, after = kernel_scalars(radio_params)
    # the spatial fields the realised channel reads, and those of the forecast's radio map (radio.spatial)
    channel = spatial_flags(radio_params)
    radio_map = (
        spatial_flags(radio_params, ob.radio_map_error_db) if ob.radio_map == "exact" else (False, False, 0.0)
    )
    # a conditional map reads the mean map and the correlation distances (in LoS, in NLoS) of the channel's field:
    # the shadowing's, else the LoS state's; (0, 0): none (no map of it, or iid draws, which no measurement predicts)
    los_dcor, sf_los_dcor, sf_nlos_dcor, _ = field_dcor_m(radio_params.scenario)
    map_dcor = (0.0, 0.0)
    if ob.radio_map == "conditional" and radio_params.shadowing == "spatial":
        map_dcor = (sf_los_dcor, sf_nlos_dcor)
    elif ob.radio_map == "conditional" and radio_params.los_mode == "spatial":
        map_dcor = (los_dcor, los_dcor)
    return (
        (h_bs, *before, *after, channel, radio_map, tuple(float(d) for d in map_dcor)),
        (float(assoc.d_th_m), float(assoc.gamma_th_db), float(assoc.exit_hysteresis_db), float(assoc.ho_penalty),
         CANDIDATE_ORDERS.index(assoc.candidate_order)),
        (hw.center_y_m, hw.lanes_count * hw.lane_width_m, ob.x_range_m, ob.v_range, float(assoc.quota),
         ob.sir_range_db[0], ob.sir_range_db[1], ob.vehicles_count, float(ob.sir_trend_db), float(ob.sir_forecast_s)),
    )  # fmt: skip


def _observe(
    state: CoreState,
    config: SkylaneConfig,
    traffic_params: TrafficParams,
    radio_params: RadioParams,
    envs: np.ndarray,
    flying: np.ndarray,
    statics: tuple[tuple, tuple, tuple] | None = None,
) -> np.ndarray:
    """Link budget, candidate sets, WR ranking and observations of env copies ``envs`` at the geometry of ``state``,
    written into its ``d3d_m``, ``sir_db``, ``rate_bps``, ``cand``, ``wr``, ``load`` and ``obs`` (the radio draws
    come from its generators); returns the action mask [E, U, 5 + n_rf] of every copy. ``flying`` [len(envs), U]
    bool: the UAVs of those copies in the air; only they get candidates and an observation. ``statics``:
    ``_observe_statics`` of the config (the core keeps them)."""
    radio, assoc, view = statics or _observe_statics(config, radio_params)
    U, B = config.uavs.n_uavs, config.bs.n_bs
    whole = len(envs) == len(state.slot)
    sel = slice(None) if whole else envs
    st = state.traffic
    heading = st.f[sel, F_HEADING]
    # the UAVs' altitudes (altitude_m's); on a flat highway one value, without asking for every vehicle's
    if traffic_params.lane_altitudes_m is None:
        z = np.empty(len(envs) * U)
        z.fill(traffic_params.altitude_m)
    else:
        z = np.ascontiguousarray(altitude_m(st, traffic_params)[sel, :U]).reshape(-1)
    los_u, shadow_n = _radio_draws(radio_params, state.rngs, envs, (U, B))
    n_draws = (len(envs) * U, B)
    mask = np.empty((*state.serving.shape, N_TRANSPORT_ACTIONS + config.association.n_rf), dtype=bool)
    _observe_envs(
        envs, flying, st.f, st.b, z, np.cos(heading), np.sin(heading), state.bs_xy,
        row_coefficients(radio_params, z),
        _NO_DRAWS if los_u is None else los_u.reshape(n_draws),
        _NO_DRAWS if shadow_n is None else shadow_n.reshape(n_draws), state.waves,
        radio, assoc, view, state.serving, state.slot, state.book.handovers,
        state.d3d_m, state.sir_db, state.rate_bps, state.cand, state.wr, state.load, state.shadow_db, state.los,
        state.obs, mask,
    )  # fmt: skip
    return mask


def _radio_draws(
    radio_params: RadioParams, rngs: list[np.random.Generator], envs: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The random LoS and shadowing draws [len(envs), U, B] of ``envs``, from their generators (None: not drawn)."""
    los_u = shadow_n = None
    if radio_params.los_mode == "random":
        los_u = np.stack([rngs[e].random(shape) for e in envs])
    if radio_params.shadowing == "iid":
        shadow_n = np.stack([rngs[e].standard_normal(shape) for e in envs])
    return los_u, shadow_n


# ----------------------------------------------------------------------------------------------------- checkpoint
def _checkpoint_key(f: Field) -> str:
    """The name of a field of CoreState (or of its tally) in a checkpoint: its own, unless it was renamed since
    checkpoints were first written (then the old name, so that every checkpoint resumes)."""
    return f.metadata.get("checkpoint_key", f.name)


def _dump(value: Any) -> Any:
    """A field of CoreState that is not an array, as plain NumPy / Python data."""
    if isinstance(value, TrafficState):
        return {"f": value.f.copy(), "i": value.i.copy(), "b": value.b.copy()}
    if isinstance(value, list):  # the generators
        return [rng.bit_generator.state for rng in value]
    return {_checkpoint_key(f): getattr(value, f.name).copy() for f in fields(value)}  # a dataclass of arrays


def _load(current: Any, stored: Any) -> Any:
    """``stored`` (an array, or ``_dump``'s data) as a new field of the kind of ``current``."""
    if isinstance(current, np.ndarray):
        return np.array(stored, dtype=current.dtype)
    if isinstance(current, TrafficState):
        return TrafficState(
            np.array(stored["f"], np.float64), np.array(stored["i"], np.int64), np.array(stored["b"], bool)
        )
    if isinstance(current, list):
        rngs = []
        for bit_state in stored:
            rng = np.random.default_rng()
            rng.bit_generator.state = bit_state
            rngs.append(rng)
        return rngs
    return type(current)(
        **{
            f.name: np.array(stored[_checkpoint_key(f)], dtype=getattr(current, f.name).dtype)
            for f in fields(current)
        }
    )


def _draw_layout(rng: np.random.Generator, config: SkylaneConfig) -> np.ndarray:
    """BS positions uniform over the area (docs/MODEL.md section 2)."""
    size = np.array([config.area.width_m, config.area.height_m])
    return rng.random((config.bs.n_bs, 2)) * size
