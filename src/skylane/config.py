"""One validated configuration tree for skylane (docs/MODEL.md sections 2-7).

Every section is a frozen dataclass whose defaults are the scenario of docs/MODEL.md. Each field carries its allowed range in
its metadata, so one validator serves all of them (skylane.validation, shared with TrafficParams and RadioParams): a
bad value fails when the config is built or loaded, with a message that names the field, the value and what is
allowed. Unknown keys in a TOML file are errors, so a typo never passes silently (unlike highway-env's config dicts).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from skylane.files import atomic_write_text
from skylane.registry import HANDOVER_COSTS, LEARNERS, SCENARIOS
from skylane.validation import ConfigError, _Section, param

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# TS 38.331's FilterCoefficient values (ENUMERATED fc0 ... fc9, fc11, fc13, fc15, fc17, fc19): association.a3_filter_k
A3_FILTER_COEFFICIENTS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 13, 15, 17, 19)

__all__ = [
    "AgentConfig",
    "AreaConfig",
    "AssociationConfig",
    "BaseStationConfig",
    "ConfigError",
    "DQNConfig",
    "EpisodeConfig",
    "HighwayConfig",
    "ObservationConfig",
    "RadioConfig",
    "RewardConfig",
    "SkylaneConfig",
    "UavConfig",
    "flat_table",
    "from_dict",
    "load_config",
    "save_config",
    "with_overrides",
    "with_table",
]


@dataclass(frozen=True)
class AreaConfig(_Section):
    """The served area (docs/MODEL.md section 2): x in [0, width_m], y in [0, height_m]."""

    width_m: float = param(2000.0, lo=0.0, lo_open=True, hi=1e6, doc="extent along the highway (x), m")
    height_m: float = param(1000.0, lo=0.0, lo_open=True, hi=1e6, doc="extent across the highway (y), m")


@dataclass(frozen=True)
class BaseStationConfig(_Section):
    """Terrestrial base stations (docs/MODEL.md section 2)."""

    n_bs: int = param(15, lo=1, hi=1000, doc="number of BSs")
    layout: str = param(
        "random",
        choices=("random", "fixed", "seeded"),
        doc="random: re-drawn at every reset; fixed: `positions_m`; seeded: drawn once from `layout_seed`",
    )
    positions_m: tuple[tuple[float, float], ...] = param((), doc="BS (x, y) coordinates for layout = 'fixed'")
    layout_seed: int = param(0, lo=0, doc="seed of the layout drawn once for layout = 'seeded'")

    def _check(self) -> None:
        if self.layout == "fixed" and len(self.positions_m) != self.n_bs:
            raise ConfigError(
                "positions_m", list(self.positions_m), f"exactly n_bs = {self.n_bs} (x, y) pairs"
            )


@dataclass(frozen=True)
class HighwayConfig(_Section):
    """The straight aerial highway along +x (docs/MODEL.md section 2); lane 0 is the leftmost (smallest y)."""

    lanes_count: int = param(5, lo=1, hi=64, doc="number of lanes")
    lane_width_m: float = param(4.0, lo=0.0, lo_open=True, hi=100.0, doc="lane width, m")
    center_y_m: float = param(500.0, doc="y of the highway's centre line, m")
    altitude_m: float = param(100.0, lo=0.0, lo_open=True, hi=300.0, doc="UAV altitude of every lane, m")
    lane_altitudes_m: tuple[float, ...] = param(
        (),
        lo=0.0,
        lo_open=True,
        hi=300.0,
        doc="one altitude per lane (a stacked 3D highway); empty: altitude_m",
    )

    def _check(self) -> None:
        if self.lane_altitudes_m and len(self.lane_altitudes_m) != self.lanes_count:
            raise ConfigError(
                "lane_altitudes_m",
                list(self.lane_altitudes_m),
                f"empty or lanes_count = {self.lanes_count} values",
            )

    @property
    def lane0_y_m(self) -> float:
        """Centre of lane 0: lane k's centre is at ``center_y_m + (k - (lanes_count - 1) / 2) * lane_width_m``."""
        return self.center_y_m - (self.lanes_count - 1) / 2 * self.lane_width_m

    @property
    def altitudes_m(self) -> tuple[float, ...]:
        return self.lane_altitudes_m or (self.altitude_m,) * self.lanes_count


@dataclass(frozen=True)
class UavConfig(_Section):
    """The UAVs: controlled agents and IDM/MOBIL background traffic (docs/MODEL.md sections 2 and 5)."""

    n_uavs: int = param(5, lo=1, hi=256, doc="controlled UAVs (the agents)")
    n_background: int = param(0, lo=0, hi=256, doc="background UAVs flown by IDM/MOBIL")
    length_m: float = param(
        5.0, lo=0.0, lo_open=True, hi=100.0, doc="body length (highway-env's vehicle box)"
    )
    width_m: float = param(2.0, lo=0.0, lo_open=True, hi=100.0, doc="body width")
    target_speed: float = param(
        10.0, lo=0.0, lo_open=True, hi=100.0, doc="the experiment's target speed v, m/s"
    )
    target_speeds: tuple[float, ...] = param(
        (5.0, 10.0, 15.0, 20.0), lo=0.0, hi=100.0, doc="DiscreteMetaAction target speeds; v_min, v_max = ends"
    )
    spawn_x_m: tuple[float, float] = param((300.0, 500.0), lo=0.0, doc="x range of the initial placement, m")
    target_speed_mode: str = param(
        "spawn",
        choices=("spawn", "cap"),
        option=True,
        doc="spawn: v sets the spawn speed and spacing only (the paper as built); cap: also the UAVs' top speed "
        "(FASTER stops at v), so v is a speed limit, as the paper's 'target speed' reads",
    )

    def _check(self) -> None:
        if len(self.target_speeds) < 1 or list(self.target_speeds) != sorted(set(self.target_speeds)):
            raise ConfigError(
                "target_speeds", list(self.target_speeds), "a non-empty, strictly increasing list"
            )
        if self.target_speed not in self.target_speeds:
            # the UAVs spawn at v and FASTER / SLOWER move between the set-points: a v off the grid would spawn them
            # at a speed no action returns to
            raise ConfigError(
                "target_speed", self.target_speed, f"one of target_speeds {list(self.target_speeds)}"
            )
        if not self.spawn_x_m[0] < self.spawn_x_m[1]:
            raise ConfigError("spawn_x_m", list(self.spawn_x_m), "[lo, hi] with lo < hi")

    @property
    def v_min(self) -> float:
        return self.target_speeds[0]

    @property
    def v_max(self) -> float:
        return self.target_speeds[-1]

    @property
    def top_speed(self) -> float:
        """The fastest set-point a UAV may fly: v_max, or v itself when target_speed_mode = 'cap'."""
        return self.target_speed if self.target_speed_mode == "cap" else self.v_max


@dataclass(frozen=True)
class RadioConfig(_Section):
    """The ground-to-air channel and link (docs/MODEL.md section 3; 3GPP TR 36.777 Annex B, TR 38.901 antenna)."""

    scenario: str = param("uma-av", choices=SCENARIOS, doc="TR 36.777 aerial scenario")
    fc_ghz: float = param(2.1, lo=0.5, hi=100.0, doc="carrier frequency, GHz")
    h_bs_m: float = param(0.0, lo=0.0, hi=300.0, doc="BS antenna height (0: the paper; 25: TR 36.777 UMa)")
    tx_power_dbm: float = param(40.0, lo=-50.0, hi=80.0, doc="BS transmit power P_T (Eq. 8), dBm")
    n_elements: int = param(8, lo=1, hi=256, doc="vertical ULA elements per sector (Eq. 4)")
    tilt_deg: float = param(10.0, lo=-90.0, hi=90.0, doc="electrical down-tilt, degrees below the horizon")
    bandwidth_hz: float = param(10e6, lo=0.0, lo_open=True, hi=1e10, doc="bandwidth W (Eq. 10), Hz")
    pathloss: str = param("mean", choices=("mean", "excess"), doc="Eq. 7 mean path loss, or FSPL + excess")
    los_mode: str = param(
        "mean",
        choices=("mean", "random", "spatial"),
        doc="mean: Eq. 7; random: LoS drawn per link/slot; spatial: LoS state of a correlated field per BS, "
        "persistent along the path (TR 38.901 7.6.3.3)",
    )
    shadowing: str = param(
        "none",
        choices=("none", "iid", "spatial"),
        legacy=((False, "none"), (True, "iid")),
        doc="log-normal shadow fading with TR 36.777's sigma: none; iid (drawn per link/slot; `true` before); "
        "spatial: a field per BS correlated as exp(-d / d_cor) (TR 38.901 Table 7.5-6)",
    )
    noise: bool = param(False, doc="SINR with thermal noise instead of the paper's SIR")
    noise_figure_db: float = param(9.0, lo=0.0, hi=30.0, doc="UAV receiver noise figure, dB")
    eta_los_db: float = param(1.0, lo=0.0, hi=100.0, doc="excess loss in LoS for pathloss = 'excess', dB")
    eta_nlos_db: float = param(20.0, lo=0.0, hi=100.0, doc="excess loss in NLoS for pathloss = 'excess', dB")

    def radio_params(self) -> Any:
        """The radio model's own parameter object (skylane.radio.RadioParams)."""
        from skylane.radio import RadioParams

        return RadioParams(**self.to_dict())


@dataclass(frozen=True)
class AssociationConfig(_Section):
    """Candidates, weighted rate, quota and handover accounting (docs/MODEL.md section 4)."""

    n_rf: int = param(5, lo=1, hi=64, doc="candidate BSs per UAV (the comm action size)")
    d_th_m: float = param(1000.0, lo=0.0, lo_open=True, doc="maximal BS-UAV distance d_th (3D), m")
    gamma_th_db: float = param(-10.0, lo=-100.0, hi=100.0, doc="candidate SIR threshold gamma_th, dB")
    quota: int = param(5, lo=1, hi=1000, doc="UAVs a BS serves at most (Q)")
    ho_penalty: float = param(0.1, lo=0.0, hi=1.0, doc="mu of Eq. 12 for a handover")
    ping_pong_slots: int = param(
        3, lo=1, hi=1000, doc="a handover back within this many slots is a ping-pong"
    )
    candidate_order: str = param(
        "wr",
        choices=("wr", "serving_first", "stable"),
        option=True,
        doc="the comm action's index order: wr (by weighted rate, the paper); serving_first (the serving BS at "
        "index 0, the rest by WR); stable (a candidate keeps its index while it stays one, new ones fill free "
        "indices by WR)",
    )
    exit_hysteresis_db: float = param(
        0.0,
        lo=0.0,
        hi=100.0,
        option=True,
        doc="the serving BS leaves the candidate set only below gamma_th minus this, dB (0: the paper)",
    )
    # the `a3` rule baseline (skylane.baselines.A3Policy, docs/MODEL.md section 7.8): TS 38.331's event A3
    a3_offset_db: float = param(
        3.0,
        lo=-15.0,
        hi=30.0,
        option=True,
        doc="the a3 rule's Off + Hys of TS 38.331's A3 entering condition Mn - Hys > Mp + Off, dB (a3-Offset "
        "-15..15 plus hysteresis 0..15; the rule hands over at the report, so only their sum acts)",
    )
    a3_ttt_s: float = param(
        0.0,
        lo=0.0,
        hi=60.0,
        option=True,
        doc="the a3 rule's timeToTrigger: a neighbour's entering condition must have held for at least this long, "
        "s (0: hand over in the slot it first holds)",
    )
    a3_filter_k: int = param(
        0,
        choices=A3_FILTER_COEFFICIENTS,
        option=True,
        doc="the a3 rule's layer-3 filterCoefficient k of TS 38.331 5.5.3.2, F_n = (1 - a) F_(n-1) + a M_n with "
        "a = 1/2^(k/4), one measurement per slot (0: no filtering)",
    )


@dataclass(frozen=True)
class RewardConfig(_Section):
    """Rewards, Eqs. 13-14 with docs/MODEL.md section 6's normalisation."""

    w1: float = param(0.3, lo=0.0, hi=1.0, doc="speed weight of r_tran")
    w2: float = param(0.7, lo=0.0, hi=1.0, doc="collision weight of r_tran")
    w3: float = param(1.0, lo=0.0, hi=1.0, doc="weight of r_comm")
    sir_ref_db: float = param(5.0, lo=-50.0, hi=50.0, doc="SIR at which the normalised rate R~ reaches 1, dB")
    handover_cost: str = param(
        "cumulative",
        choices=HANDOVER_COSTS,
        option=True,
        doc="what r_comm charges for handovers: cumulative (Eq. 14, R~ (1 - min(1, H / t))) or per_event "
        "(R~ (1 - c eta), c = handover_penalty, only in the slot of a handover); metrics always use Eq. 14",
    )
    handover_penalty: float = param(0.5, lo=0.0, hi=1.0, option=True, doc="c of handover_cost = 'per_event'")
    comm_scale: float = param(
        1.0,
        lo=0.0,
        lo_open=True,
        hi=100.0,
        option=True,
        doc="the learner's r_comm (the env's reward, of handover_cost's form) times this; metrics always use Eq. 14",
    )

    def _check(self) -> None:
        if self.w1 + self.w2 <= 0:
            raise ConfigError("w2", self.w2, "w1 + w2 > 0")


@dataclass(frozen=True)
class EpisodeConfig(_Section):
    """Slots and physics (docs/MODEL.md section 1)."""

    # at most 5000: the oracle's back-pointers grow as T^2 (5000 slots: 0.3 GB per UAV at 5 candidates)
    duration: int = param(40, lo=1, hi=5_000, doc="slots per episode (truncation)")
    simulation_frequency: int = param(15, lo=1, hi=1000, doc="physics substeps per second")
    policy_frequency: int = param(1, lo=1, hi=1000, doc="slots (policy steps) per second")

    def _check(self) -> None:
        if self.simulation_frequency % self.policy_frequency:
            raise ConfigError(
                "simulation_frequency",
                self.simulation_frequency,
                f"a multiple of policy_frequency = {self.policy_frequency}",
            )


@dataclass(frozen=True)
class ObservationConfig(_Section):
    """Per-UAV observation (docs/MODEL.md section 6)."""

    vehicles_count: int = param(5, lo=1, hi=64, doc="kinematics rows V (self first, then nearest UAVs)")
    x_range_m: float = param(
        100.0, lo=0.0, lo_open=True, doc="relative x mapped to [-1, 1] (highway-env: 5 v_max)"
    )
    v_range: float = param(
        40.0, lo=0.0, lo_open=True, doc="velocity mapped to [-1, 1] (highway-env: 2 v_max)"
    )
    sir_range_db: tuple[float, float] = param((-30.0, 30.0), doc="SIR mapped to [-1, 1], dB")
    sir_trend_db: float = param(
        0.0,
        lo=0.0,
        hi=100.0,
        option=True,
        doc="0: each candidate row's third entry is Q_i / Q_max (the paper; 1 with one quota); > 0: it is the "
        "candidate's SIR change since the previous slot instead, +-this many dB mapped to [-1, 1]",
    )
    sir_forecast_s: float = param(
        0.0,
        lo=0.0,
        hi=60.0,
        option=True,
        doc="0: the SIR-change entry of sir_trend_db looks back one slot; > 0: it looks ahead, the candidate's SIR "
        "predicted this many seconds ahead at the UAV's present velocity on the mean channel (a radio map of the "
        "BS layout) minus its SIR now (needs sir_trend_db > 0, its scale)",
    )

    radio_map: str = param(
        "mean",
        choices=("mean", "exact", "conditional"),
        option=True,
        doc="the radio map of sir_forecast_s: mean (path loss + antenna at the BS layout, what a planning tool "
        "knows; the paper's forecast), exact (the realised spatial fields of radio.shadowing / radio.los_mode "
        "= 'spatial' too, a perfectly measured map; with neither, the same as mean) or conditional (the mean map "
        "plus each link's present measured deviation from it times exp(-travel / d_cor): what the mean map and "
        "the present measurement predict, d_cor the shadowing field's, else the LoS-state field's; with neither "
        "field, the same as mean)",
    )
    radio_map_error_db: float = param(
        0.0,
        lo=0.0,
        hi=30.0,
        option=True,
        doc="sigma (dB) of a second, independent spatial field added to the exact map's path loss: a map measured "
        "with this error (0: none; needs radio_map = 'exact')",
    )

    def _check(self) -> None:
        if not self.sir_range_db[0] < self.sir_range_db[1]:
            raise ConfigError("sir_range_db", list(self.sir_range_db), "[lo, hi] with lo < hi")
        if self.radio_map != "mean" and self.sir_forecast_s <= 0.0:
            raise ConfigError(
                "radio_map", self.radio_map, "'mean' unless sir_forecast_s > 0 (the map's reader)"
            )
        if self.radio_map_error_db > 0.0 and self.radio_map != "exact":
            raise ConfigError(
                "radio_map_error_db",
                self.radio_map_error_db,
                "0 unless radio_map = 'exact' (the map it perturbs)",
            )
        if self.sir_forecast_s > 0.0 and self.sir_trend_db <= 0.0:
            raise ConfigError(
                "sir_forecast_s",
                self.sir_forecast_s,
                "0 unless sir_trend_db > 0 (the scale of the entry it fills)",
            )


@dataclass(frozen=True)
class DQNConfig(_Section):
    """The DQN family's hyperparameters, ``[agent.dqn]`` (docs/MODEL.md section 7; the paper's Adam lr, gamma and
    batch, the rest documented), read by skylane.agents.dqn."""

    lr: float = param(5e-4, lo=0.0, lo_open=True, hi=1.0, doc="Adam learning rate")
    gamma: float = param(0.8, lo=0.0, hi=1.0, doc="discount factor")
    batch_size: int = param(32, lo=1, hi=65536, doc="minibatch size")
    buffer_size: int = param(50_000, lo=1, hi=100_000_000, doc="replay capacity, transitions")
    learning_starts: int = param(1_000, lo=0, doc="transitions stored before the first update")
    updates_per_step: float = param(1.0, lo=0.0, hi=64.0, doc="gradient steps per environment step (slot)")
    eps_start: float = param(1.0, lo=0.0, hi=1.0, doc="initial epsilon")
    eps_end: float = param(0.05, lo=0.0, hi=1.0, doc="final epsilon")
    eps_fraction: float = param(0.3, lo=0.0, hi=1.0, doc="fraction of training over which epsilon decays")
    target_update: int = param(500, lo=1, doc="gradient steps between hard target-network copies")
    grad_clip: float = param(10.0, lo=0.0, lo_open=True, doc="gradient-norm clip")
    hidden: tuple[int, ...] = param((256, 256), lo=1, hi=65536, doc="shared trunk widths")
    value_hidden: int = param(128, lo=1, hi=65536, doc="state-value stream width")
    advantage_hidden: int = param(128, lo=1, hi=65536, doc="per-branch advantage width")
    dueling: str = param(
        "max", choices=("max", "mean"), doc="aggregation: max (paper Eq. 15) or mean (BDQ paper)"
    )
    loss: str = param("mse", choices=("mse", "huber"), doc="per-branch TD loss")
    branch_rewards: str = param(
        "sum",
        choices=("sum", "split"),
        doc="sum: r_tran + r_comm (Eq. 16); split: the transport branch learns r_tran, the comm branch r_comm "
        "(needs value_streams = 'per_branch')",
    )
    value_streams: str = param(
        "shared",
        choices=("shared", "per_branch"),
        option=True,
        doc="shared: one V(s) for every branch (the paper, Eq. 15); per_branch: a V_d(s) per branch",
    )
    branch_gammas: tuple[float, ...] = param(
        (),
        lo=0.0,
        hi=1.0,
        option=True,
        doc="with split branch rewards, each branch's own discount [transport, comm] (e.g. [0.8, 0]: a comm "
        "branch that learns the present slot's reward alone); empty: gamma for every branch (the paper)",
    )

    stacked_forward: bool = param(
        False,
        option=True,
        doc="the update's online forward of s and s' as one product of 2 x batch_size rows instead of two (faster; "
        "equal to rounding, bit for bit only where the BLAS treats rows independently)",
    )

    def _check(self) -> None:
        if not self.hidden:
            raise ConfigError("hidden", [], "at least one trunk width, e.g. [256, 256]")
        # a replay that never holds learning_starts transitions, or one minibatch, would make no update at all
        if self.buffer_size < max(self.batch_size, self.learning_starts):
            raise ConfigError(
                "buffer_size",
                self.buffer_size,
                f">= batch_size ({self.batch_size}) and learning_starts ({self.learning_starts}), else no update",
            )
        # one V(s) cannot equal both the transport and the comm return, and Q_d(s, a*) = V(s) in every branch:
        # split branch rewards are well-posed only with a value stream per branch
        if self.branch_rewards == "split" and self.value_streams != "per_branch":
            raise ConfigError(
                "branch_rewards", "split", "'sum', or 'split' together with value_streams = 'per_branch'"
            )
        # a branch can have its own discount only if it has its own reward and value
        if self.branch_gammas and (self.branch_rewards != "split" or len(self.branch_gammas) != 2):
            raise ConfigError(
                "branch_gammas",
                list(self.branch_gammas),
                "[] (gamma for every branch), or [transport, comm] in [0, 1] with branch_rewards = 'split'",
            )

    def discount(self) -> float | tuple[float, ...]:
        """Eq. 16's gamma, or the per-branch discounts (transport, comm) of ``branch_gammas``."""
        return self.branch_gammas or self.gamma


@dataclass(frozen=True)
class AgentConfig(_Section):
    """The learner (skylane.registry.LEARNERS), where it trains, and its hyperparameters, one table per algorithm
    family (``[agent.dqn]``).

    Before the tables, the DQN hyperparameters sat in ``[agent]`` itself (``agent.lr``): that spelling is still
    read (files, dicts, dotted overrides) and means ``agent.dqn.lr``; cell keys and resume fingerprints are taken
    in that flat layout (:meth:`identity_dict`), so results recorded before the tables keep their keys.
    """

    algo: str = param("bddqn", choices=tuple(LEARNERS), doc="the learner (skylane.registry.LEARNERS)")
    n_envs: int = param(1, lo=1, hi=65536, doc="environment copies used for training")
    device: str = param("auto", choices=("auto", "cpu", "cuda"), doc="torch device")
    dqn: DQNConfig = field(default_factory=DQNConfig)

    @classmethod
    def _legacy(cls, data: Mapping[str, Any]) -> dict[str, Any]:
        """``[agent] lr = ...`` (the flat layout) as ``[agent.dqn] lr = ...``; a flat key is applied over the table."""
        names = {f.name for f in dataclasses.fields(DQNConfig)}
        flat = {k: v for k, v in data.items() if k in names}
        if not flat:
            return dict(data)
        out = {k: v for k, v in data.items() if k not in names}
        dqn = out.get("dqn", {})
        out["dqn"] = {**dqn, **flat} if isinstance(dqn, Mapping) else dqn
        return out

    def _check(self) -> None:
        # DDQN's one Q over the joint actions has no branch to give a reward of its own
        if self.algo == "ddqn" and self.dqn.branch_rewards == "split":
            raise ConfigError(
                "algo", self.algo, "bdqn or bddqn with dqn.branch_rewards = 'split' (ddqn has no branches)"
            )

    def identity_dict(self) -> dict[str, Any]:
        """The flat layout of the agent table from before ``[agent.dqn]`` (the DQN keys beside ``algo``), so that
        cell keys and checkpoint fingerprints do not change with the layout."""
        out = super().identity_dict()
        return {**{k: v for k, v in out.items() if k != "dqn"}, **out["dqn"]}


@dataclass(frozen=True)
class SkylaneConfig(_Section):
    """The whole scenario + learner configuration; ``SkylaneConfig()`` is the default scenario (docs/MODEL.md)."""

    seed: int = param(0, lo=0, hi=2**63 - 1, doc="master seed (evaluation seeds live above 2**63)")
    area: AreaConfig = field(default_factory=AreaConfig)
    bs: BaseStationConfig = field(default_factory=BaseStationConfig)
    highway: HighwayConfig = field(default_factory=HighwayConfig)
    uavs: UavConfig = field(default_factory=UavConfig)
    radio: RadioConfig = field(default_factory=RadioConfig)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)

    def _check(self) -> None:
        from skylane.radio import altitude_range

        lo, hi = altitude_range(self.radio.scenario)
        name = "highway.lane_altitudes_m" if self.highway.lane_altitudes_m else "highway.altitude_m"
        for h in self.highway.altitudes_m:
            if not lo < h <= hi:
                raise ConfigError(
                    name,
                    h,
                    f"({lo}, {hi}] m, the UAV height range of 3GPP TR 36.777 scenario '{self.radio.scenario}'",
                )
        for i, (x, y) in enumerate(self.bs.positions_m):
            if not (0 <= x <= self.area.width_m and 0 <= y <= self.area.height_m):
                raise ConfigError(
                    f"bs.positions_m[{i}]",
                    [x, y],
                    f"inside the area [0, {self.area.width_m}] x [0, {self.area.height_m}]",
                )
        y_lo = self.highway.lane0_y_m
        y_hi = y_lo + (self.highway.lanes_count - 1) * self.highway.lane_width_m
        if not (y_lo >= 0 and y_hi <= self.area.height_m):
            raise ConfigError(
                "highway.center_y_m", self.highway.center_y_m, "lanes inside the area's y extent"
            )
        if not 0 <= self.uavs.spawn_x_m[0] < self.uavs.spawn_x_m[1] <= self.area.width_m:
            raise ConfigError("uavs.spawn_x_m", list(self.uavs.spawn_x_m), f"inside [0, {self.area.width_m}]")
        self._check_spawn_room()

    def _check_spawn_room(self) -> None:
        """Refuse a spawn range in which skylane.traffic.spawn_envs could overlap the UAVs (it raises at reset, for
        some seeds only). It places them at gaps of 0.9-1.1 times 2 (12 + v) exp(-5/40 lanes_count) and compresses
        a column longer than the range into it, so with no background UAVs every gap is at least the body length
        iff 0.9 times that spacing is, and (9/11) width / (n_uavs - 1) is wherever the column may be compressed.
        With background UAVs the spawn's own check at reset stands."""
        import math

        uav, lanes = self.uavs, self.highway.lanes_count
        n, length = uav.n_uavs, uav.length_m
        if n < 2 or uav.n_background:
            return
        spacing = 2.0 * (12.0 + uav.target_speed) * math.exp(-5 / 40 * lanes)
        width = uav.spawn_x_m[1] - uav.spawn_x_m[0]
        if 0.9 * spacing < length:
            raise ConfigError(
                "highway.lanes_count", lanes, f"a spawn spacing 2 (12 + v) exp(-5/40 lanes_count) = {spacing:.2f} m "
                f"of at least uavs.length_m / 0.9 = {length / 0.9:.2f} m: the spawn cannot place uavs.n_uavs = {n} "
                "UAVs without overlap",
            )  # fmt: skip
        need = 11.0 / 9.0 * length * (n - 1)
        if 1.1 * spacing * (n - 1) > width and width < need:
            raise ConfigError(
                "uavs.spawn_x_m", list(uav.spawn_x_m), f"a range at least {need:.1f} m wide: the spawn cannot place "
                f"uavs.n_uavs = {n} UAVs of uavs.length_m = {length} m in {width} m without overlap (it compresses "
                "their column into the range; widen it or fly fewer UAVs)",
            )  # fmt: skip


def from_dict(cls: type, data: Mapping[str, Any], prefix: str = "") -> Any:
    """Build a config section from a (TOML) mapping: unknown keys and bad values raise ConfigError."""
    if not isinstance(data, Mapping):
        raise ConfigError(prefix or "<root>", data, "a table")
    if hasattr(cls, "_legacy"):  # a section that reads an older layout of its keys
        data = cls._legacy(data)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ConfigError(
                f"{prefix}.{key}" if prefix else key,
                data[key],
                f"a known key of [{prefix or 'root'}]: " + ", ".join(sorted(names)),
            )
    kwargs = {}
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else key
        kwargs[key] = from_dict(hints[key], value, path) if dataclasses.is_dataclass(hints[key]) else value
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise err.under(prefix) from None


def load_config(path: str | os.PathLike[str]) -> SkylaneConfig:
    """Load and validate a TOML config file; missing keys take the defaults."""
    return from_dict(SkylaneConfig, read_toml(path))


TOML_MAX_BYTES = 16 * 2**20  # a config, grid or variants file is a few kB; more is the wrong file


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A TOML file as a dict; a file that is not UTF-8 TOML text raises ConfigError naming it."""
    path = Path(path)
    if path.exists() and not path.is_file():  # a FIFO or a device (/dev/urandom) would be read forever
        raise ConfigError(str(path), "<file>", "a regular TOML file (this is a folder, a pipe or a device)")
    if path.is_file() and path.stat().st_size > TOML_MAX_BYTES:
        raise ConfigError(str(path), "<file>", f"a TOML file of at most {TOML_MAX_BYTES // 2**20} MiB")
    try:  # utf-8-sig: a byte-order mark (some Windows editors write one) is no TOML statement
        return tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except RecursionError:
        raise ConfigError(str(path), "<file>", "TOML nested at most a few hundred tables deep") from None
    except UnicodeDecodeError:
        raise ConfigError(
            str(path), "<file>", "a UTF-8 TOML text file (this one is binary or another encoding)"
        ) from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(str(path), "<file>", f"valid TOML ({err})") from None


def save_config(config: SkylaneConfig, path: str | os.PathLike[str]) -> Path:
    """Write the resolved config as TOML, atomically (a crash never leaves half a file)."""
    return atomic_write_text(Path(path), tomli_w.dumps(config.to_dict()))


def with_overrides(config: SkylaneConfig, overrides: Mapping[str, Any]) -> SkylaneConfig:
    """A copy of ``config`` with dotted-path overrides, e.g. ``{"bs.n_bs": 10, "agent.dqn.lr": 1e-3}``, validated
    (``agent.lr``, the flat layout of before ``[agent.dqn]``, still means ``agent.dqn.lr``: AgentConfig._legacy)."""
    data = config.to_dict()
    for dotted, value in overrides.items():
        *parents, leaf = dotted.split(".")
        node = data
        for p in parents:
            if not isinstance(node.get(p), dict):
                raise ConfigError(dotted, value, "a path to a known config field")
            node = node[p]
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return from_dict(SkylaneConfig, data)


def flat_table(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested config table as ``{dotted path: value}`` (``{"bs": {"n_bs": 10}}`` -> ``{"bs.n_bs": 10}``)."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        out |= flat_table(value, path) if isinstance(value, Mapping) else {path: value}
    return out


def with_table(config: SkylaneConfig, table: Mapping[str, Any]) -> SkylaneConfig:
    """A copy of ``config`` with a nested table applied, as highway-env users write configs: ``{"bs": {"n_bs": 10},
    "uavs.target_speed": 20.0}`` (nested tables and dotted keys may mix). Unknown keys and bad values raise
    ConfigError, naming the field."""
    if not isinstance(table, Mapping):
        raise ConfigError("<root>", table, "a table (a dict of config sections or dotted keys)")
    _check_empty_tables(table, config.to_dict())
    return with_overrides(config, flat_table(table))


def _check_empty_tables(table: Mapping[str, Any], known: Mapping[str, Any], prefix: str = "") -> None:
    """An empty table sets nothing, so flat_table drops it: one that names no config section would pass unseen
    (``{"nosuch": {}}``); refuse it, naming the path. (Dotted keys are checked by with_overrides.)"""
    for key, value in table.items():
        if not isinstance(value, Mapping) or "." in str(key):
            continue
        path = f"{prefix}.{key}" if prefix else str(key)
        if not isinstance(known.get(key), Mapping):
            raise ConfigError(path, dict(value), f"a known config section of {prefix or '[root]'}")
        _check_empty_tables(value, known[key], path)
