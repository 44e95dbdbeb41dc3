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
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from skylane.association import (
    HandoverBook,
    candidate_sets,
    order_candidates,
    rank_candidates,
    resolve_association,
    serving_load,
    weighted_rate,
)
from skylane.association.candidates import NO_BS
from skylane.config import SkylaneConfig
from skylane.env.observation import build_observations, observation_bounds, observation_size
from skylane.env.reward import comm_reward, comm_reward_per_event, transport_reward
from skylane.radio import link_budget, normalised_rate
from skylane.traffic import (
    TrafficParams,
    TrafficState,
    altitude_m,
    apply_meta_actions,
    spawn_envs,
    step_slot,
)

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
    r_tele: (
        np.ndarray
    )  # [E, U] float32 in [0, 1]: the learner's (reward.handover_cost); the metrics count Eq. 14
    terminated: np.ndarray  # [E, U] bool: collided this slot
    truncated: np.ndarray  # [E, U] bool: time limit reached this slot
    valid: np.ndarray  # [E, U] bool: the UAV was flying during this step (a real transition)
    episode_done: np.ndarray  # [E] bool
    episodes: list[dict[str, Any]]  # docs/MODEL.md section 8 metrics of the episodes that ended here
    serving: np.ndarray  # [E, U] int64: serving BS after this slot's association (-1: none)
    handover: np.ndarray  # [E, U] bool: eta_k(t, t+1)


@dataclass
class _Tally:
    """Per-UAV sums over the running episode of each env copy, the source of docs/MODEL.md section 8's metrics."""

    ret_tran: np.ndarray
    ret_tele: np.ndarray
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


def check_actions(actions: np.ndarray, live: np.ndarray, action_dims: tuple[int, int]) -> np.ndarray:
    """Validate int actions [E, U, 2] of the ``live`` [E, U] UAVs against MultiDiscrete(action_dims) -> int64.

    The error names the env copy, the UAV and the branch. Actions of UAVs that are not live are ignored by the core,
    so they are not checked.
    """
    actions = np.asarray(actions)
    shape = (*live.shape, 2)
    if actions.shape != shape:
        raise ValueError(
            f"actions have shape {actions.shape}: expected {shape} (env, UAV, [meta, candidate])"
        )
    if actions.dtype == np.bool_ or not np.issubdtype(actions.dtype, np.integer):
        raise ValueError(
            f"actions have dtype {actions.dtype}: expected integers (meta-action, candidate index)"
        )
    nvec = np.asarray(action_dims)
    bad = ((actions < 0) | (actions >= nvec)) & live[..., None]
    if bad.any():  # one vectorised test on the hot path; the loop only finds the culprit
        e, k, d = np.argwhere(bad)[0]
        raise ValueError(
            f"{ACTION_BRANCHES[d]} action {int(actions[e, k, d])} of UAV {k} (env copy {e}) is out of range: "
            f"allowed 0..{nvec[d] - 1}"
        )
    return actions.astype(np.int64, copy=False)


class AerialHighwayCore:
    """The batched environment: ``reset(seed)`` and ``step(actions)`` on arrays, see the module docstring.

    With ``autoreset=False`` an env copy whose episode ended keeps its final state (``obs`` is ``next_obs``), so a
    single-episode view can hand out the final observation and render the final frame; ``new_episodes()`` then does
    what the autoreset would have done, from the same generators in the same order.
    """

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
        self.obs_low, self.obs_high = observation_bounds(config.observation.vehicles_count, self.n_rf)
        self.traffic_params = _traffic_params(config)
        self.radio_params = config.radio.radio_params()
        self._fixed_layout = self._initial_layout(config)

        E, U, B = n_envs, self.n_uavs, self.n_bs
        self.traffic = TrafficState.empty(E, self.n_vehicles)
        self.bs_xy = np.zeros((E, B, 2))
        self.serving = np.full((E, U), NO_BS, dtype=np.int64)
        self.alive = np.zeros((E, U), dtype=bool)
        self.slot = np.zeros(E, dtype=np.int64)
        self.book = HandoverBook.empty(E, U)
        self.tally = _Tally.empty(E, U)
        self.rngs: list[np.random.Generator] = []
        # the link budget, candidates and WR of the current geometry: computed once per slot, used by the next step
        self.d3d_m = np.zeros((E, U, B))
        self.sir_db = np.zeros((E, U, B))
        self.rate_bps = np.zeros((E, U, B))
        self.cand = np.full((E, U, self.n_rf), NO_BS, dtype=np.int64)
        self.wr = np.zeros((E, U, self.n_rf))
        self.load = np.zeros((E, B), dtype=np.int64)
        self._obs = np.zeros((E, U, self.obs_dim), dtype=np.float32)
        self._fixed_order = np.ascontiguousarray(np.broadcast_to(np.arange(U), (E, U)))
        self._link_rows = (np.arange(E * U) * B).reshape(E, U)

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
        self.rngs = [np.random.default_rng(s) for s in streams]
        return self._start_episodes(np.arange(self.n_envs))

    def new_episodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Start the next episode of every env copy from its running generator; (obs, mask) as ``reset``."""
        if not self.rngs:
            return self.reset()
        return self._start_episodes(np.arange(self.n_envs))

    def _start_episodes(self, envs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._reset_envs(envs)
        self._observe(envs)
        return self._obs.copy(), self.action_mask()

    def _reset_envs(self, envs: np.ndarray) -> None:
        uav = self.config.uavs
        rngs = [self.rngs[e] for e in envs]
        # each copy has its own generator, so drawing every layout before every spawn keeps each stream's
        # order (layout, then vehicles) while the spawn and its checks run batched
        if self._fixed_layout is not None:
            self.bs_xy[envs] = self._fixed_layout
        else:
            for e, rng in zip(envs, rngs):
                self.bs_xy[e] = _draw_layout(rng, self.config)
        arrays = spawn_envs(
            self.traffic_params,
            rngs,
            self.n_uavs,
            uav.n_background,
            x_range=uav.spawn_x_m,
            speed=uav.target_speed,
        )
        self.traffic.write_envs(envs, arrays, self.traffic_params)
        self.serving[envs] = NO_BS
        self.alive[envs] = True
        self.slot[envs] = 0
        self.book.reset(envs)
        self.tally.reset(envs)

    # ------------------------------------------------------------------------------------------------------ step
    def step(self, actions: np.ndarray, autopilot: np.ndarray | None = None) -> StepResult:
        """Advance every env copy by one slot. ``actions`` int [E, U, 2] = (meta-action, candidate index).

        ``autopilot`` [E, U] flies UAVs with IDM + MOBIL instead of their meta-actions (skylane.traffic): bool (at
        each UAV's own set-point, the target speed it spawned with) or float (at these set-points in m/s; NaN: not
        on autopilot). None: every UAV flies its meta-actions.
        """
        if not self.rngs:
            raise RuntimeError("call reset() before step()")
        actions = check_actions(actions, self.alive, self.action_dims)
        E, U = self.n_envs, self.n_uavs
        cfg = self.config
        valid = self.alive.copy()

        # 1. association: quota resolution in a random order (only draws it when a BS could overflow)
        choice = np.where(valid, actions[..., 1], -1)
        order = self._service_order()
        old = self.serving
        self.serving = resolve_association(
            choice, self.cand, self.wr, order, cfg.association.quota, self.n_bs
        )
        self.slot += 1
        handover = self.book.record(old, self.serving, self.slot, cfg.association.ping_pong_slots)
        xi = self.book.ho_probability(self.slot)

        # 2. communication reward on the serving link of the geometry the UAVs observed (Eq. 14); the metrics always
        # count Eq. 14, whatever reward.handover_cost the learner is given
        connected = self.serving != NO_BS
        link = self._link_rows + np.maximum(self.serving, 0)  # flat index of each UAV's serving link
        sir0 = self.sir_db.reshape(-1)[link]
        rate0 = np.where(connected, self.rate_bps.reshape(-1)[link], 0.0)
        norm_rate = normalised_rate(sir0, cfg.reward.sir_ref_db)
        r_comm = np.where(valid, comm_reward(norm_rate, xi, connected, cfg.reward.w3), 0.0).astype(np.float32)
        r_tele = r_comm
        if cfg.reward.handover_cost == "per_event":
            r_tele = comm_reward_per_event(
                norm_rate, handover, connected, cfg.reward.w3, cfg.reward.handover_penalty
            )
            r_tele = np.where(valid, r_tele, 0.0).astype(np.float32)

        # 3. transport: meta-actions at the first substep, then the slot's physics
        meta = np.full((E, self.n_vehicles), -1, dtype=np.int64)
        meta[:, :U] = np.where(valid, actions[..., 0], -1)
        self.traffic.autopilot[:, :U] = self._autopilot(autopilot, valid)
        apply_meta_actions(self.traffic, self.traffic_params, meta)
        crashed_now = step_slot(self.traffic, self.traffic_params)

        # 4. transport reward (Eq. 13), terminations, truncations
        collided = crashed_now[:, :U] & valid
        speed = self.traffic.speed[:, :U]
        r_tran = transport_reward(
            speed, collided, cfg.uavs.v_min, cfg.uavs.v_max, cfg.reward.w1, cfg.reward.w2
        )
        r_tran = np.where(valid, r_tran, 0.0).astype(np.float32)
        terminated = collided
        flying = valid & ~collided
        truncated = flying & (self.slot >= cfg.episode.duration)[:, None]
        self.traffic.active &= ~self.traffic.crashed  # a collided UAV leaves the airspace
        self.serving = np.where(flying, self.serving, NO_BS)  # ... and frees its BS

        self._tally(valid, r_tran, r_comm, speed, rate0, sir0, connected, collided)

        # 5. link budget, candidates and observation at the new positions
        self.alive = flying
        self._observe(np.arange(E))
        next_obs, next_mask = self._obs.copy(), self.action_mask()
        self.alive = flying & ~truncated

        serving = self.serving.copy()  # before any reset below
        done = ~self.alive.any(axis=1)
        episodes: list[dict[str, Any]] = []
        obs, mask = next_obs, next_mask
        if done.any():
            envs = np.flatnonzero(done)
            episodes = [self._episode_metrics(e) for e in envs]
        if done.any() and self.autoreset:
            obs, mask = self._start_episodes(envs)
        return StepResult(
            obs, mask, next_obs, next_mask, r_tran, r_tele, terminated, truncated, valid, done, episodes,
            serving, handover,
        )  # fmt: skip

    def _autopilot(self, autopilot: np.ndarray | None, valid: np.ndarray) -> np.ndarray | bool:
        """Which UAVs the autopilot flies this slot; float set-points become their target speeds."""
        if autopilot is None:
            return False
        autopilot = np.asarray(autopilot)
        if autopilot.dtype.kind != "f":
            return autopilot.astype(bool) & valid
        on = ~np.isnan(autopilot) & valid
        target = self.traffic.target_speed[:, : self.n_uavs]  # a view: the assignment writes the state
        target[on] = autopilot[on]
        return on

    def _service_order(self) -> np.ndarray:
        if self.n_uavs <= self.config.association.quota:  # no BS can overflow: the order cannot matter
            return self._fixed_order
        return np.stack([rng.permutation(self.n_uavs) for rng in self.rngs])

    # --------------------------------------------------------------------------------------------- observation
    def _observe(self, envs: np.ndarray) -> None:
        """Link budget, candidate sets, WR ranking and observations of ``envs`` at the current geometry."""
        cfg = self.config
        U = self.n_uavs
        whole = len(envs) == self.n_envs
        sel = slice(None) if whole else envs
        st = self.traffic
        xyz = np.stack([st.x[sel, :U], st.y[sel, :U], altitude_m(st, self.traffic_params)[sel, :U]], axis=-1)
        los_u, shadow_n = self._radio_draws(envs)
        lb = link_budget(self.radio_params, self.bs_xy[sel], xyz, los_u=los_u, shadow_n=shadow_n)
        alive = self.alive[sel]
        serving = self.serving[sel]
        assoc = cfg.association
        cand = candidate_sets(
            lb.d3d_m,
            lb.sir_db,
            alive,
            self.n_rf,
            assoc.d_th_m,
            assoc.gamma_th_db,
            serving,
            assoc.exit_hysteresis_db,
        )
        load = serving_load(serving, self.n_bs)
        wr = weighted_rate(lb.rate_bps, cand, serving, load, assoc.ho_penalty)
        cand, wr = rank_candidates(cand, wr)
        if assoc.candidate_order != "wr":
            # the last slot's lists, for "stable"; none at the start of an episode
            previous = np.where((self.slot[sel] == 0)[:, None, None], NO_BS, self.cand[sel])
            cand, wr = order_candidates(cand, wr, serving, previous, assoc.candidate_order)
        self.d3d_m[sel], self.sir_db[sel], self.rate_bps[sel] = lb.d3d_m, lb.sir_db, lb.rate_bps
        self.cand[sel], self.wr[sel], self.load[sel] = cand, wr, load

        heading = st.heading[sel]
        vx, vy = st.speed[sel] * np.cos(heading), st.speed[sel] * np.sin(heading)
        xi = self.book.ho_probability(self.slot)[sel]
        ob, hw = cfg.observation, cfg.highway
        out = np.empty((len(envs), U, self.obs_dim), dtype=np.float32)
        build_observations(
            st.x[sel], st.y[sel], vx, vy, st.active[sel], alive, U, hw.center_y_m,
            hw.lanes_count * hw.lane_width_m, ob.x_range_m, ob.v_range, cand, lb.sir_db, load,
            float(cfg.association.quota), serving, xi, ob.sir_range_db[0], ob.sir_range_db[1], ob.vehicles_count, out,
        )  # fmt: skip
        self._obs[sel] = out

    def _radio_draws(self, envs: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        shape = (self.n_uavs, self.n_bs)
        los_u = shadow_n = None
        if self.radio_params.los_mode == "random":
            los_u = np.stack([self.rngs[e].random(shape) for e in envs])
        if self.radio_params.shadowing:
            shadow_n = np.stack([self.rngs[e].standard_normal(shape) for e in envs])
        return los_u, shadow_n

    def observations(self) -> np.ndarray:
        """[E, U, D] float32: a copy of the current observation of every UAV (zeros for one that is done)."""
        return self._obs.copy()

    def action_mask(self) -> np.ndarray:
        """[E, U, 5 + n_rf] bool: every meta-action is valid; tele indices past the candidate list are masked."""
        mask = np.empty((self.n_envs, self.n_uavs, N_TRANSPORT_ACTIONS + self.n_rf), dtype=bool)
        mask[..., :N_TRANSPORT_ACTIONS] = True
        mask[..., N_TRANSPORT_ACTIONS:] = self.cand != NO_BS
        return mask

    # ------------------------------------------------------------------------------------------------- metrics
    def _tally(self, valid, r_tran, r_tele, speed, rate, sir, connected, collided) -> None:
        t = self.tally
        t.ret_tran += r_tran
        t.ret_tele += r_tele
        t.slots += valid
        t.speed += np.where(valid, speed, 0.0)
        t.rate += np.where(valid, rate, 0.0)
        live_link = valid & connected
        t.sir += np.where(live_link, sir, 0.0)
        t.connected += live_link
        t.collided += collided

    def _episode_metrics(self, e: int) -> dict[str, Any]:
        """docs/MODEL.md section 8 for env copy e's finished episode; returns are per-UAV means of the episode sums."""
        t, b = self.tally, self.book
        slots = t.slots[e].sum()
        links = t.connected[e].sum()
        collisions = int(t.collided[e].sum())
        return {
            "env": int(e),
            "transport_return": float(t.ret_tran[e].mean()),
            "comm_return": float(t.ret_tele[e].mean()),
            "handovers": int(b.handovers[e].sum()),
            "ho_rate": float(b.handovers[e].sum() / max(slots, 1)),
            "ping_pongs": int(b.ping_pongs[e].sum()),
            "link_failures": int(b.link_failures[e].sum()),
            "outage": float(1.0 - links / max(slots, 1)),
            "collisions": collisions,
            "collision_rate": collisions / self.n_uavs,
            "mean_speed": float(t.speed[e].sum() / max(slots, 1)),
            "mean_rate_mbps": float(t.rate[e].sum() / max(slots, 1) / 1e6),
            "mean_sir_db": float(t.sir[e].sum() / links) if links else float("nan"),
            "length": int(self.slot[e]),
        }

    # ---------------------------------------------------------------------------------------------- checkpoint
    def get_state(self) -> dict[str, Any]:
        """Everything that determines the future of the batch, as plain NumPy / Python data (for checkpoints)."""
        arrays = {
            name: getattr(self, name).copy()
            for name in (
                "bs_xy",
                "serving",
                "alive",
                "slot",
                "d3d_m",
                "sir_db",
                "rate_bps",
                "cand",
                "wr",
                "load",
                "_obs",
            )
        }
        return {
            "arrays": arrays,
            "traffic": {"f": self.traffic.f.copy(), "i": self.traffic.i.copy(), "b": self.traffic.b.copy()},
            "book": self.book.state(),
            "tally": {k: v.copy() for k, v in vars(self.tally).items()},
            "rngs": [rng.bit_generator.state for rng in self.rngs],
        }

    def set_state(self, state: dict[str, Any]) -> None:
        for name, value in state["arrays"].items():
            setattr(self, name, np.array(value, dtype=getattr(self, name).dtype))
        tr = state["traffic"]
        self.traffic = TrafficState(
            np.array(tr["f"], np.float64), np.array(tr["i"], np.int64), np.array(tr["b"], bool)
        )
        self.book.load_state(state["book"])
        for name, value in state["tally"].items():
            setattr(self.tally, name, np.array(value, dtype=np.float64))
        self.rngs = []
        for s in state["rngs"]:
            rng = np.random.default_rng()
            rng.bit_generator.state = s
            self.rngs.append(rng)


def _draw_layout(rng: np.random.Generator, config: SkylaneConfig) -> np.ndarray:
    """BS positions uniform over the area (docs/MODEL.md section 2)."""
    size = np.array([config.area.width_m, config.area.height_m])
    return rng.random((config.bs.n_bs, 2)) * size
