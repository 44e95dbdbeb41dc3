"""Ground-to-air channel of 3GPP TR 36.777 Annex B: LoS probability, path loss, shadowing.

All functions are vectorised NumPy in float64 and broadcast over any shape. Distances in metres,
carrier frequency ``fc_ghz`` in GHz, heights above ground in metres, ``log`` is log10 (docs/MODEL.md section 3).

Scenario names follow TR 36.777: ``"uma-av"`` (urban macro, the paper's), ``"umi-av"`` (urban micro),
``"rma-av"`` (rural macro). Aerial heights outside a scenario's range raise ``ValueError``: below
22.5 m (10 m for RMa-AV) the TR points back to the terrestrial TR 38.901 model, above 300 m it has no model.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skylane.radio.geometry import distance_3d_m

SCENARIOS: tuple[str, ...] = ("uma-av", "umi-av", "rma-av")

# TR 36.777 Table B-1 height ranges, lower bound exclusive, upper bound inclusive.
_ALTITUDE_RANGES_M: dict[str, tuple[float, float]] = {
    "uma-av": (22.5, 300.0),
    "umi-av": (22.5, 300.0),
    "rma-av": (10.0, 300.0),
}
# Heights above which Table B-1 gives P_LoS = 1 (UMi-AV has a formula over its whole range).
_FULL_LOS_ABOVE_M: dict[str, float] = {"uma-av": 100.0, "umi-av": np.inf, "rma-av": 40.0}
# Table B-2 gives the UMa-AV NLoS law for h <= 100 m only; above, P_LoS = 1 gives it zero weight,
# and it is evaluated at 100 m so that it stays finite and continuous (used only by figures / tests).
_UMA_NLOS_MAX_H_M = 100.0


def check_scenario(scenario: str) -> str:
    """Return ``scenario`` if it is one of ``SCENARIOS``, else raise ``ValueError`` naming the choices."""
    if scenario not in _ALTITUDE_RANGES_M:
        raise ValueError(f"unknown 3GPP TR 36.777 scenario {scenario!r}; choose one of {SCENARIOS}")
    return scenario


def altitude_range(scenario: str) -> tuple[float, float]:
    """UAV height range ``(lo, hi)`` in metres of TR 36.777 Table B-1: valid iff ``lo < h <= hi``."""
    return _ALTITUDE_RANGES_M[check_scenario(scenario)]


def check_altitude(scenario: str, h_uav_m: ArrayLike) -> None:
    """Raise ``ValueError`` (value and allowed range in the message) if any height is outside Table B-1."""
    lo, hi = altitude_range(scenario)
    h = np.asarray(h_uav_m, dtype=np.float64)
    bad = ~((h > lo) & (h <= hi))  # also catches NaN
    if np.any(bad):
        value = float(h[bad].flat[0])
        raise ValueError(
            f"UAV altitude {value!r} m is outside the {scenario} range {lo} < h <= {hi} m "
            "(3GPP TR 36.777 Table B-1)"
        )


class LosBreakpoints(NamedTuple):
    """Table B-1 constants per UAV height: d1 (m; +inf where P_LoS = 1) and p1 (m)."""

    d1_m: NDArray[np.float64]
    p1_m: NDArray[np.float64]


def los_breakpoints(scenario: str, h_uav_m: ArrayLike) -> LosBreakpoints:
    """d1 and p1 of TR 36.777 Table B-1 (the paper's Eq. 6 constants) for each height.

    Where the table gives P_LoS = 1 (UMa-AV above 100 m, RMa-AV above 40 m), d1 = +inf, so that the
    single rule "P = 1 if d2D <= d1" covers both branches.
    """
    check_altitude(scenario, h_uav_m)
    h = np.asarray(h_uav_m, dtype=np.float64)
    log_h = np.log10(h)
    if scenario == "uma-av":
        d1 = np.maximum(460.0 * log_h - 700.0, 18.0)
        p1 = 4300.0 * log_h - 3800.0
    elif scenario == "umi-av":
        d1 = np.maximum(294.05 * log_h - 432.94, 18.0)
        p1 = 233.98 * log_h - 0.95
    else:  # rma-av
        d1 = np.maximum(1350.8 * log_h - 1602.0, 18.0)
        p1 = np.maximum(15021.0 * log_h - 16053.0, 1000.0)
    full_los = h > _FULL_LOS_ABOVE_M[scenario]
    # p1 is unused where P_LoS = 1; a placeholder of 1 m keeps exp(-d2D/p1) finite in vectorised code.
    return LosBreakpoints(np.where(full_los, np.inf, d1), np.where(full_los, 1.0, p1))


def los_probability(scenario: str, d2d_m: ArrayLike, h_uav_m: ArrayLike) -> NDArray[np.float64]:
    """P_LoS of TR 36.777 Table B-1 (paper Eq. 6): 1 if d2D <= d1, else d1/d2D + exp(-d2D/p1) (1 - d1/d2D)."""
    d1, p1 = los_breakpoints(scenario, h_uav_m)
    d2d = np.asarray(d2d_m, dtype=np.float64)
    # d2D <= d1 covers d2D = 0, so the division below never meets a zero where its value is kept.
    safe_d = np.maximum(d2d, 1.0)
    ratio = np.minimum(d1 / safe_d, 1.0)
    p = ratio + np.exp(-safe_d / p1) * (1.0 - ratio)
    return np.where(d2d <= d1, 1.0, p)


class PathlossCoefficients(NamedTuple):
    """Table B-2 laws written as L = a + b log10(d3D) per UAV height (dB; d3D in m)."""

    los_a: NDArray[np.float64]
    los_b: NDArray[np.float64]
    nlos_a: NDArray[np.float64]
    nlos_b: NDArray[np.float64]


def fspl_intercept_db(fc_ghz: ArrayLike) -> NDArray[np.float64]:
    """20 log10(40 pi fc / 3): free-space loss at 1 m for fc in GHz (= 20 log10(4 pi f / c))."""
    return 20.0 * np.log10(40.0 * np.pi * np.asarray(fc_ghz, dtype=np.float64) / 3.0)


def pathloss_coefficients(scenario: str, h_uav_m: ArrayLike, fc_ghz: ArrayLike) -> PathlossCoefficients:
    """The LoS and NLoS laws of TR 36.777 Table B-2 before their max() floors, as (a, b) pairs.

    UMi-AV LoS is additionally floored by FSPL and the UMi-AV / RMa-AV NLoS laws by the LoS loss;
    ``pathloss_los_db`` / ``pathloss_nlos_db`` apply those floors (see ``LOS_FLOORED_BY_FSPL``).
    """
    check_altitude(scenario, h_uav_m)
    h = np.asarray(h_uav_m, dtype=np.float64)
    log_h = np.log10(h)
    log_fc_20 = 20.0 * np.log10(np.asarray(fc_ghz, dtype=np.float64))
    fs = fspl_intercept_db(fc_ghz)
    if scenario == "uma-av":
        # LoS: 28 + 22 log d3D + 20 log fc; NLoS: -17.5 + (46 - 7 log h) log d3D + 20 log(40 pi fc / 3)
        los_a, los_b = 28.0 + log_fc_20, np.full_like(h, 22.0)
        nlos_a = -17.5 + fs
        nlos_b = 46.0 - 7.0 * np.log10(np.minimum(h, _UMA_NLOS_MAX_H_M))
    elif scenario == "umi-av":
        # LoS: 30.9 + (22.25 - 0.5 log h) log d3D + 20 log fc; NLoS: 32.4 + (43.2 - 7.6 log h) log d3D + 20
        # log fc
        los_a, los_b = 30.9 + log_fc_20, 22.25 - 0.5 * log_h
        nlos_a, nlos_b = 32.4 + log_fc_20, 43.2 - 7.6 * log_h
    else:  # rma-av
        # LoS: max(23.9 - 1.8 log h, 20) log d3D + 20 log(40 pi fc / 3);
        # NLoS: -12 + (35 - 5.3 log h) log d3D + 20 log(40 pi fc / 3)
        los_a, los_b = fs, np.maximum(23.9 - 1.8 * log_h, 20.0)
        nlos_a, nlos_b = -12.0 + fs, 35.0 - 5.3 * log_h
    shape = np.broadcast_shapes(h.shape, np.shape(fc_ghz))
    return PathlossCoefficients(*(np.broadcast_to(c, shape) for c in (los_a, los_b, nlos_a, nlos_b)))


# Which Table B-2 laws carry a max() floor: UMi-AV LoS >= FSPL; UMi-AV and RMa-AV NLoS >= LoS.
LOS_FLOORED_BY_FSPL: dict[str, bool] = {"uma-av": False, "umi-av": True, "rma-av": False}
NLOS_FLOORED_BY_LOS: dict[str, bool] = {"uma-av": False, "umi-av": True, "rma-av": True}


def fspl_db(d3d_m: ArrayLike, fc_ghz: ArrayLike) -> NDArray[np.float64]:
    """Free-space path loss FSPL = 20 log d3D + 20 log(40 pi fc / 3) (TR 36.777 Table B-2 note), in dB."""
    return 20.0 * np.log10(np.asarray(d3d_m, dtype=np.float64)) + fspl_intercept_db(fc_ghz)


def pathloss_los_db(
    scenario: str, d2d_m: ArrayLike, h_uav_m: ArrayLike, h_bs_m: ArrayLike, fc_ghz: ArrayLike
) -> NDArray[np.float64]:
    """LoS path loss of TR 36.777 Table B-2 (the paper's L^LoS in Eq. 7), in dB."""
    coef = pathloss_coefficients(scenario, h_uav_m, fc_ghz)
    d3d = distance_3d_m(d2d_m, h_uav_m, h_bs_m)
    loss = coef.los_a + coef.los_b * np.log10(d3d)
    return np.maximum(loss, fspl_db(d3d, fc_ghz)) if LOS_FLOORED_BY_FSPL[scenario] else loss


def pathloss_nlos_db(
    scenario: str, d2d_m: ArrayLike, h_uav_m: ArrayLike, h_bs_m: ArrayLike, fc_ghz: ArrayLike
) -> NDArray[np.float64]:
    """NLoS path loss of TR 36.777 Table B-2 (the paper's L^NLoS in Eq. 7), in dB.

    UMa-AV's law is defined for h <= 100 m; above, it is evaluated at h = 100 m (P_LoS = 1 there, so it
    has zero weight in every model skylane uses).
    """
    coef = pathloss_coefficients(scenario, h_uav_m, fc_ghz)
    d3d = distance_3d_m(d2d_m, h_uav_m, h_bs_m)
    loss = coef.nlos_a + coef.nlos_b * np.log10(d3d)
    if NLOS_FLOORED_BY_LOS[scenario]:
        loss = np.maximum(loss, pathloss_los_db(scenario, d2d_m, h_uav_m, h_bs_m, fc_ghz))
    return loss


def mean_pathloss_db(
    scenario: str,
    d2d_m: ArrayLike,
    h_uav_m: ArrayLike,
    h_bs_m: ArrayLike,
    fc_ghz: ArrayLike,
    p_los: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Mean path loss L = P L_LoS + (1 - P) L_NLoS in dB (paper Eq. 7; TR 36.777 Tables B-1, B-2).

    ``p_los`` defaults to Table B-1's probability; passing a drawn 0/1 LoS state instead gives the
    path loss of that state (the option ``los_mode = "random"``).
    """
    p = los_probability(scenario, d2d_m, h_uav_m) if p_los is None else np.asarray(p_los, dtype=np.float64)
    los = pathloss_los_db(scenario, d2d_m, h_uav_m, h_bs_m, fc_ghz)
    nlos = pathloss_nlos_db(scenario, d2d_m, h_uav_m, h_bs_m, fc_ghz)
    return p * los + (1.0 - p) * nlos


def excess_pathloss_db(
    d2d_m: ArrayLike,
    h_uav_m: ArrayLike,
    h_bs_m: ArrayLike,
    fc_ghz: ArrayLike,
    scenario: str = "uma-av",
    eta_los_db: float = 1.0,
    eta_nlos_db: float = 20.0,
    p_los: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """The "excess" path loss FSPL + eta_LoS P + eta_NLoS (1 - P) in dB (docs/MODEL.md section 3, "excess" option).

    The excess losses eta_LoS = 1 dB, eta_NLoS = 20 dB are the paper's numerical-section values; P is
    TR 36.777 Table B-1's P_LoS of ``scenario``, or a drawn 0/1 LoS state passed as ``p_los``.
    """
    p = los_probability(scenario, d2d_m, h_uav_m) if p_los is None else np.asarray(p_los, dtype=np.float64)
    free_space = fspl_db(distance_3d_m(d2d_m, h_uav_m, h_bs_m), fc_ghz)
    return free_space + eta_los_db * p + eta_nlos_db * (1.0 - p)


class ShadowingSigmas(NamedTuple):
    """Log-normal shadow-fading standard deviations (dB) of the LoS and NLoS states."""

    los_db: NDArray[np.float64]
    nlos_db: NDArray[np.float64]


def shadowing_sigmas_db(scenario: str, h_uav_m: ArrayLike) -> ShadowingSigmas:
    """Shadow-fading sigma of TR 36.777 Annex B (listed with Table B-2) for LoS and NLoS links, in dB.

    UMa-AV: LoS 4.64 exp(-0.0066 h), NLoS 6; UMi-AV: LoS max(5 exp(-0.01 h), 2), NLoS 8;
    RMa-AV: LoS 4.2 exp(-0.0046 h), NLoS 6.
    """
    check_altitude(scenario, h_uav_m)
    h = np.asarray(h_uav_m, dtype=np.float64)
    if scenario == "uma-av":
        return ShadowingSigmas(4.64 * np.exp(-0.0066 * h), np.full_like(h, 6.0))
    if scenario == "umi-av":
        return ShadowingSigmas(np.maximum(5.0 * np.exp(-0.01 * h), 2.0), np.full_like(h, 8.0))
    return ShadowingSigmas(4.2 * np.exp(-0.0046 * h), np.full_like(h, 6.0))


def shadowing_sigma_db(scenario: str, h_uav_m: ArrayLike, los_weight: ArrayLike) -> NDArray[np.float64]:
    """Shadowing sigma of a link whose LoS state has weight w: sqrt(w sigma_LoS^2 + (1 - w) sigma_NLoS^2).

    With a drawn state (w = 0 or 1) this is the TR's sigma of that state. With the mean model (w = P_LoS)
    it is the standard deviation of the shadow term of a link that is LoS with probability P, so the
    spread matches the LoS/NLoS mixture it stands for (skylane's choice; TR 36.777 leaves it open).
    """
    sig = shadowing_sigmas_db(scenario, h_uav_m)
    w = np.asarray(los_weight, dtype=np.float64)
    return np.sqrt(w * sig.los_db**2 + (1.0 - w) * sig.nlos_db**2)
