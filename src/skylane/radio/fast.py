"""numba kernel of the batched link budget (the environment's per-slot hot path).

It evaluates what ``link_budget_reference`` composes from the public NumPy functions (paper Eqs. 5-10;
TR 36.777 Tables B-1, B-2; TR 38.901 Table 7.3-1); the parity test holds the two together. Height-only
terms (Table B-1's d1, p1, the Table B-2 coefficients, the shadowing variances) arrive precomputed per UAV and
the scenario's floors as flags, so the tables live in ``channel.py``'s ``Scenario`` records only. Constants are passed in rather than read from other modules,
because a cached kernel would keep their old values.

Why it is shaped as it is (measured on one core of the development machine): a libm call costs 10-40 ns
(atan2 40, log10 16, exp 10), more than all the arithmetic of a link, and any call inside a loop stops
LLVM from vectorising it. So every elementary function here is a short series with exact coefficients
after an exact (Cody-Waite) range reduction, inlined, with errors of a few 1e-16; vectorised they cost
1.5-3 ns. The loops run over blocks of (env, UAV) *rows* for one BS at a time, so the innermost loop is
``_BLOCK`` rows long and SIMD-vectorised (a 15-BS inner loop is mostly remainder). Inputs reach that loop
unit-stride (BS coordinates and draws gathered per block, UAV coordinates as [3, R]), since strided or
indirect loads either stop the vectoriser or cost 4x; results go to block scratch [quantity, BS, row]
and are copied to the callers' [row, BS] layout per block. The rate reuses the SIR's logarithm:
log2(1 + P/I) = log2(total) - log2(I) with total = P + I.
"""

from __future__ import annotations

import math
from decimal import Decimal

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

# The per-UAV (height-only) terms the kernel reads, in the order of its ``row_coef`` table: Table B-1's d1
# (inf where P_LoS = 1) and 1/p1, Table B-2's laws a + b log10 d3D, the shadowing variances (dB^2).
ROW_COEFFICIENTS = ("d1", "inv_p1", "los_a", "los_b", "nlos_a", "nlos_b", "var_los", "var_nlos")
_BLOCK = 256  # rows per block: long vector loops, and the block's scratch (~30 kB per quantity) stays in L2
# Fast-math without "reassoc" (it would undo the Cody-Waite reductions below) and without "nnan" / "ninf"
# (d1 is +inf where P_LoS = 1, and NaNs of unselected branches must stay harmless).
_FAST = {"nsz", "arcp", "contract"}

_TAN_PI_12 = 2.0 - math.sqrt(3.0)
_SQRT3 = math.sqrt(3.0)
_SQRT2 = math.sqrt(2.0)
# atan(t) = sum_k (-1)^k t^(2k+1) / (2k+1); for |t| <= tan(pi/12) the tail after k = 12 is < 1e-16.
_ATAN_SERIES = np.array([(-1.0) ** k / (2 * k + 1) for k in range(13)])
# sin(r) = sum_k (-1)^k r^(2k+1) / (2k+1)!; for |r| <= pi/2 the tail after k = 10 is < 3e-17.
_SIN_SERIES = np.array([(-1.0) ** k / math.factorial(2 * k + 1) for k in range(11)])
# exp(r) = sum_j r^j / j!; for |r| <= ln(2)/2 the tail after j = 13 is < 5e-18.
_EXP_SERIES = np.array([1.0 / math.factorial(j) for j in range(14)])
# log(m) = 2 atanh(s) = sum_k 2 s^(2k+1) / (2k+1), s = (m-1)/(m+1); |s| <= 0.1716 leaves a tail < 1e-18 after k=10.
_LOG_SERIES = np.array([2.0 / (2 * k + 1) for k in range(11)])
# pi and ln 2 split in a high part with 21 trailing zero bits (so that k c_hi is exact for |k| < 2^21) and
# the rest, for Cody and Waite's reduction x - k c_hi - k c_lo; the ln 2 pair is fdlibm's.
_PI_DIGITS = Decimal("3.14159265358979323846264338327950288419716939937510")
_PI_HI = float((np.array(math.pi).view(np.int64) & ~np.int64(2**21 - 1)).view(np.float64))
_PI_LO = float(_PI_DIGITS - Decimal(_PI_HI))
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.0 / math.log(2.0)
_INV_LN10 = 1.0 / math.log(10.0)
_DB_TO_LN = math.log(10.0) / 10.0


@intrinsic
def _float_bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64 (an LLVM bitcast; numba has no scalar view)."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def _bits_float(typingctx, i):
    """The float64 whose IEEE-754 bits are the int64 ``i``."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _exp(x: float) -> float:
    """exp(x) for x >= -700 (smaller x give exp(-700)): x = k ln2 + r, exp x = 2^k exp r."""
    x = max(x, -700.0)
    k = math.floor(x * _INV_LN2 + 0.5)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    acc = _EXP_SERIES[13]
    for j in range(12, -1, -1):
        acc = acc * r + _EXP_SERIES[j]
    return acc * _bits_float((np.int64(k) + 1023) << 52)


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _log(x: float) -> float:
    """Natural log of a positive normal float64: x = m 2^e with m in [sqrt(1/2), sqrt(2))."""
    bits = _float_bits(x)
    m = _bits_float((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # mantissa in [1, 2)
    e = float((bits >> 52) - 1023)
    big = m > _SQRT2
    m = 0.5 * m if big else m
    e = e + 1.0 if big else e
    s = (m - 1.0) / (m + 1.0)
    z = s * s
    acc = _LOG_SERIES[10]
    for k in range(9, -1, -1):
        acc = acc * z + _LOG_SERIES[k]
    return e * _LN2_HI + (s * acc + e * _LN2_LO)


_TINY = 2.0**-900  # atan2 is scale-free: inputs this small are scaled up by _TINY_SCALE first
_TINY_SCALE = 2.0**900


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _atan2_first_quadrant(y: float, x: float) -> float:
    """atan2(y, x) for x, y >= 0 (0 when both are 0).

    With lo = min, hi = max, atan(lo/hi) is in [0, pi/4]; above tan(pi/12) it is pi/6 + atan(s) with
    s = (sqrt3 lo - hi) / (sqrt3 hi + lo), so the series runs for |s| <= tan(pi/12), after one division.
    """
    lo = min(x, y)
    hi = max(x, y)
    if hi < _TINY:  # subnormal inputs would lose the ratio in the products below; a power of 2 scales exactly
        lo *= _TINY_SCALE
        hi *= _TINY_SCALE
    reduce = lo > _TAN_PI_12 * hi
    num = _SQRT3 * lo - hi if reduce else lo
    den = _SQRT3 * hi + lo if reduce else hi
    s = num / den if den > 0.0 else 0.0
    z = s * s
    acc = _ATAN_SERIES[12]
    for k in range(11, -1, -1):
        acc = acc * z + _ATAN_SERIES[k]
    a = (math.pi / 6.0 if reduce else 0.0) + s * acc
    return a if y <= x else 0.5 * math.pi - a


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _sin(x: float) -> float:
    """sin(x) for |x| < 2^21 pi (here |x| <= N pi): x = k pi + r, |r| <= pi/2, sin x = (-1)^k sin r."""
    k = math.floor(x / _PI_HI + 0.5)
    r = (x - k * _PI_HI) - k * _PI_LO
    z = r * r
    acc = _SIN_SERIES[10]
    for j in range(9, -1, -1):
        acc = acc * z + _SIN_SERIES[j]
    odd = k - 2.0 * math.floor(0.5 * k)
    return (1.0 - 2.0 * odd) * r * acc


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def link_budget_kernel(
    bs_xy: np.ndarray,  # [E, B, 2]
    h_bs: float,
    uav_xyz: np.ndarray,  # [3, R], R = E * U rows (env-major): x, y, z each contiguous
    row_env: np.ndarray,  # [R] env index of each row
    row_coef: np.ndarray,  # [8, R] per-row terms, rows of ROW_COEFFICIENTS
    fspl_a: float,  # 20 log10(40 pi fc / 3)
    los_floor_fspl: bool,
    nlos_floor_los: bool,
    excess: bool,
    eta_los_db: float,
    eta_nlos_db: float,
    los_u: np.ndarray,  # [R, B] uniform draws, or shape (0, 0) for the mean model
    shadow_n: np.ndarray,  # [R, B] standard normal draws, or shape (0, 0) without shadowing
    tx_power_dbm: float,
    n_elements: int,
    sin_tilt: float,
    noise_mw: float,
    bandwidth_hz: float,
    consts: tuple,  # (G_max, theta_3dB, phi_3dB, SLA_V, A_max, AF floor dB, SIR cap dB, d3D floor m)
    d2d_out: np.ndarray,  # [R, B] outputs
    d3d_out: np.ndarray,
    rx_out: np.ndarray,
    sir_out: np.ndarray,
    rate_out: np.ndarray,
) -> None:
    g_max, theta_3db, phi_3db, sla_v, a_max, af_floor_db, sir_cap_db, d3d_min = consts
    random_los = los_u.shape[0] > 0
    shadowing = shadow_n.shape[0] > 0
    af_floor = 10.0 ** (af_floor_db / 10.0)
    sir_cap = 10.0 ** (sir_cap_db / 10.0)
    rate_at_cap = bandwidth_hz * math.log2(1.0 + sir_cap)
    inv_theta = 1.0 / theta_3db
    inv_phi = 1.0 / phi_3db
    n_float = float(n_elements)
    n_rows, n_bs = d2d_out.shape
    # Scratch of one block, [quantity, BS, row], so that the row loops below are unit-stride.
    scratch = np.empty((5, n_bs, _BLOCK))
    s_d2, s_d3, s_rx, s_mw, s_rate = scratch
    # The BS coordinates of each row's env, gathered per block: an indirect load (bs_xy[row_env[row]]) in the
    # main loop would keep LLVM from proving it independent of the scratch stores, and from vectorising.
    bs_x = np.empty((n_bs, _BLOCK))
    bs_y = np.empty((n_bs, _BLOCK))
    # The draws too, transposed to [BS, row] (strided loads in the main loop cost 4x).
    u_draw = np.empty((n_bs, _BLOCK if random_los else 0))
    n_draw = np.empty((n_bs, _BLOCK if shadowing else 0))
    total_mw = np.empty(_BLOCK)
    log_total = np.empty(_BLOCK)
    for start in range(0, n_rows, _BLOCK):
        n = min(_BLOCK, n_rows - start)
        for i in range(n):
            env = row_env[start + i]
            for b in range(n_bs):
                bs_x[b, i] = bs_xy[env, b, 0]
                bs_y[b, i] = bs_xy[env, b, 1]
        if random_los:
            for i in range(n):
                for b in range(n_bs):
                    u_draw[b, i] = los_u[start + i, b]
        if shadowing:
            for i in range(n):
                for b in range(n_bs):
                    n_draw[b, i] = shadow_n[start + i, b]
        # Unit-stride views of this block's rows: indexing by the loop counter alone (not start + i) lets LLVM
        # bound the accesses and vectorise the loop below.
        block = slice(start, start + n)
        ux, uy, uz = uav_xyz[0, block], uav_xyz[1, block], uav_xyz[2, block]
        d1, inv_p1 = row_coef[0, block], row_coef[1, block]
        los_a, los_b, nlos_a, nlos_b = (
            row_coef[2, block],
            row_coef[3, block],
            row_coef[4, block],
            row_coef[5, block],
        )
        var_los, var_nlos = row_coef[6, block], row_coef[7, block]
        for b in range(n_bs):
            # Geometry, antenna (Eqs. 1-5), LoS weight (Table B-1), path loss (Eq. 7 / excess), Eq. 8.
            for i in range(n):
                dx = ux[i] - bs_x[b, i]
                dy = uy[i] - bs_y[b, i]
                dh = uz[i] - h_bs
                d2 = math.sqrt(dx * dx + dy * dy)
                r = math.sqrt(d2 * d2 + dh * dh)
                d3 = max(r, d3d_min)
                # theta - 90 deg = -elevation, and only its square enters A_V.
                off_v = _atan2_first_quadrant(abs(dh), d2) * inv_theta
                a_v = -min(12.0 * off_v * off_v, sla_v)
                # |azimuth| in [0, pi]; with boresights at 0 and +-120 deg the nearest one has the largest A_H,
                # so one offset replaces the max over the 3 sectors of Eq. 5.
                az = _atan2_first_quadrant(abs(dy), abs(dx))
                az = math.pi - az if dx < 0.0 else az
                off_h = (az if az <= math.pi / 3.0 else abs(az - 2.0 * math.pi / 3.0)) * inv_phi
                a_h = -min(12.0 * off_h * off_h, a_max)
                element = g_max - min(-(a_v + a_h), a_max)
                half_psi = 0.5 * math.pi * ((dh / r if r > 0.0 else 0.0) + sin_tilt)
                s1 = _sin(half_psi)
                s_n = _sin(n_float * half_psi)
                # psi = 0 or a grating lobe: the limit |AF|^2 = N.
                af2 = n_float if abs(s1) < 1e-12 else s_n * s_n / (n_float * s1 * s1)
                af2 = max(af2, af_floor)
                ratio = d1[i] / d2
                p_los = ratio + _exp(-d2 * inv_p1[i]) * (1.0 - ratio)
                w = 1.0 if d2 <= d1[i] else p_los
                if random_los:
                    w = 1.0 if u_draw[b, i] < w else 0.0
                log_d3 = _log(d3) * _INV_LN10
                fspl = fspl_a + 20.0 * log_d3
                if excess:
                    loss = fspl + eta_los_db * w + eta_nlos_db * (1.0 - w)
                else:
                    los = los_a[i] + los_b[i] * log_d3
                    if los_floor_fspl:
                        los = max(los, fspl)
                    nlos = nlos_a[i] + nlos_b[i] * log_d3
                    if nlos_floor_los:
                        nlos = max(nlos, los)
                    loss = w * los + (1.0 - w) * nlos
                if shadowing:
                    loss += math.sqrt(w * var_los[i] + (1.0 - w) * var_nlos[i]) * n_draw[b, i]
                rx = tx_power_dbm + element + 10.0 * _INV_LN10 * _log(af2) - loss
                s_d2[b, i] = d2
                s_d3[b, i] = d3
                s_rx[b, i] = rx
                s_mw[b, i] = _exp(rx * _DB_TO_LN)
        for i in range(n):
            total_mw[i] = noise_mw
        for b in range(n_bs):
            for i in range(n):
                total_mw[i] += s_mw[b, i]
        for i in range(n):
            log_total[i] = _log(total_mw[i])
        for b in range(n_bs):
            # SIR (Eq. 9; interference = total - own, as in sir_db) and rate (Eq. 10), the SIR over s_mw.
            for i in range(n):
                p_mw = s_mw[b, i]
                interference = total_mw[i] - p_mw
                capped = interference <= 0.0 or p_mw >= sir_cap * interference
                log_i = _log(interference if not capped else 1.0)
                s_mw[b, i] = sir_cap_db if capped else s_rx[b, i] - 10.0 * _INV_LN10 * log_i
                s_rate[b, i] = rate_at_cap if capped else bandwidth_hz * _INV_LN2 * (log_total[i] - log_i)
        # Back to the callers' [row, BS] layout, one quantity at a time.
        for out, tmp in (
            (d2d_out, s_d2),
            (d3d_out, s_d3),
            (rx_out, s_rx),
            (sir_out, s_mw),
            (rate_out, s_rate),
        ):
            for i in range(n):
                for b in range(n_bs):
                    out[start + i, b] = tmp[b, i]
