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
log2(1 + P/I) = log2(total) - log2(I) with total = P + I. The spatial channel's sums of sinusoids
(``radio.spatial``) run link by link in ``_spatial_block``, each vectorised over its sinusoids, with phases in
half-turns so that the sine's range reduction is exact (``_sinpi``).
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
# sin(pi r) = sum_k (-1)^k pi^(2k+1) r^(2k+1) / (2k+1)!; for |r| <= 1/2 the tail after k = 8 is < 3e-14 (the fields'
# sines: 2e-14 of 32 of them, scaled by sqrt(2/32) and a sigma of 8 dB, stays below 1e-12 dB).
_SINPI_SERIES = np.array([(-1.0) ** k * math.pi ** (2 * k + 1) / math.factorial(2 * k + 1) for k in range(9)])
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
_INV_SQRT2 = 1.0 / math.sqrt(2.0)


def _erfcx_series(degree: int, x_max: float) -> np.ndarray:
    """Chebyshev coefficients of erfcx(x) = exp(x^2) erfc(x) on [0, x_max], interpolated at degree + 1 Chebyshev
    nodes from libm's erfc (erfcx is entire and smooth there: the coefficients fall below 1e-15 by degree 32)."""
    j = np.arange(degree + 1) + 0.5
    x = 0.5 * x_max * (1.0 + np.cos(np.pi * j / (degree + 1)))
    values = np.array([math.exp(v * v) * math.erfc(v) for v in x])
    c = (2.0 / (degree + 1)) * np.cos(np.pi * np.outer(np.arange(degree + 1), j) / (degree + 1)) @ values
    c[0] *= 0.5
    return c


# Phi of the LoS field (|g| <= sqrt(2 N) = 8 for N = 32 sinusoids, so x = |g| / sqrt 2 <= 5.66 < 6): erfc from this
# series is within 2e-15 of libm's, which costs 40-70 ns a call here and keeps the loop from vectorising.
_ERFCX_X_MAX = 6.0
_ERFCX_SERIES = _erfcx_series(32, _ERFCX_X_MAX)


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
    return _odd_series(k, (x - k * _PI_HI) - k * _PI_LO, _SIN_SERIES)


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _odd_series(k: float, r: float, series: np.ndarray) -> float:
    """(-1)^k r sum_j series[j] r^(2j), by Horner's rule: a sine of the reduced argument r, period k."""
    z = r * r
    acc = series[series.shape[0] - 1]
    for j in range(series.shape[0] - 2, -1, -1):
        acc = acc * z + series[j]
    odd = k - 2.0 * math.floor(0.5 * k)
    return (1.0 - 2.0 * odd) * r * acc


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _sinpi(t: float) -> float:
    """sin(pi t): t = n + r with n = round(t), exactly (no constant to split), and sin(pi t) = (-1)^n sin(pi r)."""
    n = math.floor(t + 0.5)
    return _odd_series(n, t - n, _SINPI_SERIES)


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _normal_cdf(g: float) -> float:
    """Phi(g) = erfc(-g / sqrt 2) / 2 = exp(-x^2) erfcx(x) / 2 (or 1 minus it for g > 0), x = |g| / sqrt 2 (at most
    _ERFCX_X_MAX), erfcx by Clenshaw's recurrence on its Chebyshev series."""
    x = min(abs(g) * _INV_SQRT2, _ERFCX_X_MAX)
    t = 2.0 * x / _ERFCX_X_MAX - 1.0
    b1 = b2 = 0.0
    for k in range(_ERFCX_SERIES.shape[0] - 1, 0, -1):
        b0 = 2.0 * t * b1 - b2 + _ERFCX_SERIES[k]
        b2 = b1
        b1 = b0
    tail = 0.5 * _exp(-x * x) * (t * b1 - b2 + _ERFCX_SERIES[0])
    return tail if g <= 0.0 else 1.0 - tail


@njit(cache=True, inline="always", fastmath=_FAST, error_model="numpy")
def _field(waves, env, f, b, x, y, z, terms):
    """Field ``f`` of BS ``b`` of env copy ``env`` at (x, y, z) (radio.spatial.field_values): its sum of sinusoids,
    their phases in half-turns, vectorised over the sinusoids (contiguous in ``waves``) into ``terms``, then
    summed in four interleaved partial sums (one sum would wait on each addition in turn)."""
    n_sin = terms.shape[0]
    for m in range(n_sin):
        t = waves[env, f, 0, b, m] * x + waves[env, f, 1, b, m] * y
        terms[m] = _sinpi(t + waves[env, f, 2, b, m] * z + waves[env, f, 3, b, m])
    s0 = s1 = s2 = s3 = 0.0
    for m in range(0, n_sin - 3, 4):
        s0 += terms[m]
        s1 += terms[m + 1]
        s2 += terms[m + 2]
        s3 += terms[m + 3]
    for m in range(n_sin - n_sin % 4, n_sin):
        s0 += terms[m]
    return math.sqrt(2.0 / n_sin) * ((s0 + s1) + (s2 + s3))


@njit(cache=True, fastmath=_FAST, error_model="numpy")
def _spatial_block(waves, spatial, envs, ux, uy, uz, var_los, var_nlos, s_los, s_shadow, terms, state):
    """The spatial channel (radio.spatial) of one block's rows (env copies ``envs``, positions ``ux, uy, uz``), link
    by link: with ``state``, the LoS state from the LoS field through the normal CDF (TR 38.901 7.6.3.3), where
    P_LoS < 1, into ``s_los``; else each state's shadowing field with its sigma where the link has weight in that
    state (one field where the state is 0 / 1; both with a mean LoS weight, whose variance is then the mixture's)
    and the map error, added to ``s_shadow``. A function of its own, called once per block, so that the kernel's
    vectorised loops stay as they were without a spatial channel; each field's sum over its sinusoids is
    vectorised (~1.3 ns a sine on the development machine)."""
    _, spatial_shadow, map_error_db = spatial
    n, n_bs = envs.shape[0], s_los.shape[0]
    if state:
        g_los = np.empty((n_bs, n))
        for i in range(n):
            for b in range(n_bs):
                w = s_los[b, i]
                g_los[b, i] = _field(waves, envs[i], 0, b, ux[i], uy[i], uz[i], terms) if w < 1.0 else 0.0
        for b in range(n_bs):
            # vectorised over the rows (Clenshaw's recurrence is a chain of 32 steps); P = 1 stays LoS: Phi(0) < 1
            for i in range(n):
                s_los[b, i] = 1.0 if _normal_cdf(g_los[b, i]) < s_los[b, i] else 0.0
        return
    for i in range(n):
        env = envs[i]
        x, y, z = ux[i], uy[i], uz[i]
        for b in range(n_bs):
            w = s_los[b, i]
            if spatial_shadow and w > 0.0:
                s_shadow[b, i] += math.sqrt(w * var_los[i]) * _field(waves, env, 1, b, x, y, z, terms)
            if spatial_shadow and w < 1.0:
                s_shadow[b, i] += math.sqrt((1.0 - w) * var_nlos[i]) * _field(
                    waves, env, 2, b, x, y, z, terms
                )
            if map_error_db > 0.0:
                s_shadow[b, i] += map_error_db * _field(waves, env, 3, b, x, y, z, terms)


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
    waves: np.ndarray,  # [E, F, 4, B, N] the spatial fields' sinusoids (radio.spatial), or shape (0, F, 4, 0, 0)
    spatial: tuple,  # (LoS state from its field, shadowing from its fields, map error sigma dB; 0: none)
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
    shadow_out: np.ndarray,  # [R, B] the shadowing (and map error) added to the loss, dB
    los_out: np.ndarray,  # [R, B] the LoS weight: P_LoS (mean model) or the state, 0 / 1
) -> None:
    g_max, theta_3db, phi_3db, sla_v, a_max, af_floor_db, sir_cap_db, d3d_min = consts
    random_los = los_u.shape[0] > 0
    shadowing = shadow_n.shape[0] > 0
    spatial_los, spatial_shadow, map_error_db = spatial
    terms = np.empty(waves.shape[4])  # one field's sinusoids at one link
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
    # Each link's LoS weight and shadowing, computed before the main loop: there, two more stores would take more
    # runtime alias checks than LLVM allows and stop it vectorising (measured: 43 -> 4 M links/s); loads do not.
    s_los = np.empty((n_bs, _BLOCK))
    s_shadow = np.empty((n_bs, _BLOCK))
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
            # The LoS weight: Table B-1's P_LoS, or the drawn state; each option its own loop, so that every loop
            # stays branch-free and vectorised.
            for i in range(n):
                dx = ux[i] - bs_x[b, i]
                dy = uy[i] - bs_y[b, i]
                d2 = math.sqrt(dx * dx + dy * dy)
                ratio = d1[i] / d2
                p_los = ratio + _exp(-d2 * inv_p1[i]) * (1.0 - ratio)
                s_los[b, i] = 1.0 if d2 <= d1[i] else p_los
            if random_los:
                for i in range(n):
                    s_los[b, i] = 1.0 if u_draw[b, i] < s_los[b, i] else 0.0
        if spatial_los:
            _spatial_block(
                waves, spatial, row_env[block], ux, uy, uz, var_los, var_nlos, s_los, s_shadow, terms, True
            )
        for b in range(n_bs):
            if shadowing:
                for i in range(n):
                    w = s_los[b, i]
                    s_shadow[b, i] = math.sqrt(w * var_los[i] + (1.0 - w) * var_nlos[i]) * n_draw[b, i]
            else:
                s_shadow[b, :n] = 0.0
        if spatial_shadow or map_error_db > 0.0:
            _spatial_block(
                waves, spatial, row_env[block], ux, uy, uz, var_los, var_nlos, s_los, s_shadow, terms, False
            )
        for b in range(n_bs):
            # Geometry, antenna (Eqs. 1-5), path loss (Eq. 7 / excess) of that LoS weight, Eq. 8.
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
                w = s_los[b, i]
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
                loss += s_shadow[b, i]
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
        for out, tmp in ((shadow_out, s_shadow), (los_out, s_los)):
            for i in range(n):
                for b in range(n_bs):
                    out[start + i, b] = tmp[b, i]


@njit(cache=True)
def conditional_sir_forecast(
    rx_ahead_mean: np.ndarray,  # [R, B] received power (dBm) at the point ahead on the mean map
    rx_now_mean: np.ndarray,  # [R, B] the same at the present point
    rx_now: np.ndarray,  # [R, B] the realised (measured) received power at the present point
    los_now: np.ndarray,  # [R, B] the links' present LoS weight (0 / 1 under a LoS-state field)
    travel_m: np.ndarray,  # [R] the distance from the present point to the point ahead
    dcor_los_m: float,  # the shadowing's correlation distances in LoS and NLoS
    dcor_nlos_m: float,
    noise_mw: float,
    sir_cap_db: float,
    sir_out: np.ndarray,  # [R, B] the forecast SIR, dB
) -> None:
    """The SIR ahead that the mean map and the present measurement predict (observation.radio_map =
    "conditional", docs/MODEL.md 3.12): each link's received power is the mean map's at the point ahead plus rho times
    its present deviation from the mean map, rho = exp(-travel / d_cor), d_cor the shadowing's for the link's present
    LoS weight. For a field correlated as exp(-d / d_cor) this is the conditional mean given the present value, and
    along a straight path the past adds nothing to it (the field is then Markov). The SIR of those powers is Eq. 9
    as the link budget computes it (interference = total - own, capped at sir_cap_db)."""
    n_rows, n_bs = rx_now.shape
    cap = 10.0 ** (sir_cap_db / 10.0)
    rx = np.empty(n_bs)
    p_mw = np.empty(n_bs)
    for r in range(n_rows):
        total = noise_mw
        for b in range(n_bs):
            w = los_now[r, b]
            rho = math.exp(-travel_m[r] / (w * dcor_los_m + (1.0 - w) * dcor_nlos_m))
            rx[b] = rx_ahead_mean[r, b] + rho * (rx_now[r, b] - rx_now_mean[r, b])
            p_mw[b] = 10.0 ** (rx[b] / 10.0)
            total += p_mw[b]
        for b in range(n_bs):
            interference = total - p_mw[b]
            if interference <= 0.0 or p_mw[b] >= cap * interference:
                sir_out[r, b] = sir_cap_db
            else:
                sir_out[r, b] = rx[b] - 10.0 * math.log10(interference)
