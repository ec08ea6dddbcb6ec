"""Branch-free scalar exp / log / normal pdf+tail for the numba kernels, so loops vectorise.

Why: a call to libm's ``exp``/``log``/``erfc`` inside a particle loop stops LLVM from
vectorising it (this llvmlite has no SVML), which costs ~70 ns per particle in the EKF step.
Everything here is straight-line float64 code (selects, bit casts, ``llvm.fma``) that
``inline="always"`` pastes into the caller's loop, where LLVM turns it into packed AVX-512
instructions (checked in tests/pf/test_vmath.py by reading the assembly). The CALLER must be
compiled with ``error_model="numpy"`` (as the kernels are): inlined code takes the caller's error
model, and a Python-model division carries a ZeroDivisionError branch that blocks vectorising.

Accuracy (measured, see tests): ``vexp`` and ``vlog`` are within 1 ulp of numpy (~0.5 ulp of
the true value); ``phi_q`` gives the pdf to <= 4e-16 relative and Q = P(Z > x) to ~1e-15
relative for |x| <= 8; beyond, up to ~4e-15 / 7e-15 near |x| = 35 (exp2sum adds the tail
of -x^2/2 as rl (1 + r), not rl e^r; tools/vmath_coefficients.py measures it). Finite and
in [0, 1] for every x.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic

from sumo_pf.jit import njit

_JIT = dict(cache=True, fastmath=False, error_model="numpy", inline="always")


@intrinsic
def f64_to_i64(typingctx, x):  # type: ignore[no-untyped-def]
    """The bits of a float64 as an int64 (LLVM bitcast: free, and it vectorises)."""
    if not isinstance(x, (types.Float, types.Integer)):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        v = context.cast(builder, args[0], sig.args[0], types.float64)
        return builder.bitcast(v, ir.IntType(64))

    return types.int64(x), codegen


@intrinsic
def i64_to_f64(typingctx, i):  # type: ignore[no-untyped-def]
    """The float64 whose bits are the int64 ``i`` (LLVM bitcast)."""
    if not isinstance(i, types.Integer):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        v = context.cast(builder, args[0], sig.args[0], types.int64)
        return builder.bitcast(v, ir.DoubleType())

    return types.float64(i), codegen


@intrinsic
def _fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """llvm.fma.f64: a*b + c with one rounding (one vfmadd on this machine)."""
    if not all(isinstance(t, types.Float) for t in (a, b, c)):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        vs = [context.cast(builder, v, t, types.float64) for v, t in zip(args, sig.args)]
        return builder.fma(*vs)

    return types.float64(a, b, c), codegen


@njit(**_JIT)
def _two_prod_err(a: float, b: float, p: float) -> float:
    """a*b - p exactly, for p = fl(a*b) (representable, so fma gives it exactly)."""
    return _fma(a, b, -p)


# --------------------------------------------------------------------------- exp
_SHIFT = 6755399441055744.0  # 1.5 * 2**52: adding it rounds to an integer held in the low bits
_SHIFT_BITS = 0x4338000000000000  # f64_to_i64(_SHIFT)
_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # fdlibm: 32 significant bits, so k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_EXP_LO = -746.0  # exp(-746) rounds to 0; clamping keeps 2^k constructible
_EXP_HI = 710.0  # exp(710) overflows to inf through the two-factor scaling
# Taylor coefficients 1/n!, n = 3..15: |r| <= ln2/2 so the truncation is < 1e-19 relative
_E3, _E4, _E5, _E6, _E7 = 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040
_E8, _E9, _E10, _E11 = 1 / 40320, 1 / 362880, 1 / 3628800, 1 / 39916800
_E12, _E13, _E14, _E15 = 1 / 479001600, 1 / 6227020800, 1 / 87178291200, 1 / 1307674368000


@njit(**_JIT)
def exp2sum(x: float, xl: float) -> float:
    """exp(x + xl) for a tail ``xl`` far below ulp(x) (e.g. the rounding error of -z^2/2,
    which would otherwise cost up to 64 * 2^-53 relative at z = 8).

    Scheme: k = round(x / ln2) by the 1.5*2^52 trick (no int conversion, vectorises);
    r = x - k ln2 in two parts (Cody-Waite, ln2 split hi/lo); exp(r) = 1 + r + r^2/2 +
    r^3 P(r) summed as a double-double so only the last addition rounds (~0.5 ulp);
    times 2^(k/2) 2^(k - k/2) built from exponent bits, which also gives subnormals, 0
    below -745.2 and inf above 709.78 without any branch. NaN in, NaN out.
    """
    x = _EXP_LO if x < _EXP_LO else x  # NaN compares false and passes through
    x = _EXP_HI if x > _EXP_HI else x
    t = x * _LOG2E + _SHIFT
    kf = t - _SHIFT
    ki = f64_to_i64(t) - _SHIFT_BITS
    a = x - kf * _LN2_HI  # exact
    b = kf * _LN2_LO
    rh = a - b
    rl = ((a - rh) - b) + xl
    p = _E3 + rh * (_E4 + rh * (_E5 + rh * (_E6 + rh * (_E7 + rh * (_E8 + rh * (_E9 + rh * (
        _E10 + rh * (_E11 + rh * (_E12 + rh * (_E13 + rh * (_E14 + rh * _E15)))))))))))
    hi = 1.0 + rh
    lo = (1.0 - hi) + rh  # exact: |1| >= |rh|
    r2 = rh * rh
    h2 = 0.5 * r2
    s = hi + h2
    lo += (hi - s) + h2  # exact: |hi| >= h2
    small = rl * (1.0 + rh) + 0.5 * _two_prod_err(rh, rh, r2) + (r2 * rh) * p
    y = s + (lo + small)
    k1 = ki >> 1
    k2 = ki - k1
    return (y * i64_to_f64((k1 + 1023) << 52)) * i64_to_f64((k2 + 1023) << 52)


@njit(**_JIT)
def vexp(x: float) -> float:
    """exp(x), ~0.5 ulp, branch-free (see :func:`exp2sum`); exp(-inf) = 0, exp(inf) = inf."""
    return exp2sum(x, 0.0)


# --------------------------------------------------------------------------- log
_MIN_NORMAL = 2.2250738585072014e-308
_TWO54 = 18014398509481984.0
_SQRTH_BITS = 0x3FE6A09E667F3BCD  # f64_to_i64(sqrt(0.5))
# fdlibm e_log.c: minimax polynomial for (log(1+f) - f + f^2/2)/s ~ 2 atanh(s)/s - 2 in s^2
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01


@njit(**_JIT)
def vlog(x: float) -> float:
    """log(x) by fdlibm's e_log.c scheme, branch-free: x = 2^k m with m in [sqrt(1/2), sqrt(2))
    from the bits (subnormals prescaled by 2^54), f = m - 1, s = f/(2+f), log(1+f) =
    f - f^2/2 + s (f^2/2 + R(s^2)); both of fdlibm's final forms are computed and selected
    on the same mantissa test. Error < 1 ulp (fdlibm's bound).
    Specials: log(+-0) = -inf, log(x < 0) = NaN, log(inf) = inf, log(NaN) = NaN;
    subnormal x are handled exactly like normal ones.
    """
    sub = x < _MIN_NORMAL
    xs = x * _TWO54 if sub else x
    ix = f64_to_i64(xs)
    e = (ix - _SQRTH_BITS) >> 52
    m = i64_to_f64(ix - (e << 52))
    # k as a float without an int->float conversion (portable vectorisation)
    k = (i64_to_f64(e + _SHIFT_BITS) - _SHIFT) - (54.0 if sub else 0.0)
    f = m - 1.0
    hfsq = 0.5 * f * f
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    R = t2 + t1
    hx = (ix >> 32) & 0xFFFFF
    big = (hx > 0x6147A) & (hx < 0x6B851)  # fdlibm's "i > 0" (f near +0.4 / -0.29)
    ya = k * _LN2_HI - ((hfsq - (s * (hfsq + R) + k * _LN2_LO)) - f)
    yb = k * _LN2_HI - ((s * (f - R) - k * _LN2_LO) - f)
    y = ya if big else yb
    y = -np.inf if x == 0.0 else y
    y = np.nan if x < 0.0 else y
    return x if (x != x) | (x == np.inf) else y


# --------------------------------------------------------------------------- normal pdf / tail
_ISQ2PI_HI = 0.3989422804014327  # 1/sqrt(2 pi) as a double-double
_ISQ2PI_LO = -2.49232720227773e-17
_MILLS_C = 3.0
_MILLS_YMAX = 40.0  # phi(40) = 0 in float64: beyond it Q is exactly 0 (or 1)
_MILLS = (
    0.3045902987101033,
    -0.5173746232181407,
    0.30887914460045257,
    -0.11583995928708136,
    0.015374052809013479,
    0.007284047977442179,
    -0.0024836629582724334,
    -0.0008662159027257344,
    0.0003297274546538683,
    0.00017169143371760935,
    -3.1576098327889346e-05,
    -3.845951720587318e-05,
    -3.1086268678746444e-06,
    7.173751507237279e-06,
    2.9875732094453882e-06,
    -5.780953582399562e-07,
    -9.336701622831639e-07,
    -2.502960529266442e-07,
    1.252608489628825e-07,
    1.2940180057609866e-07,
    3.0786292092530325e-08,
    -2.5425047651145897e-08,
    -2.249961388908946e-08,
    -7.237977420699732e-10,
    6.090961667755964e-09,
    1.4848269192361592e-09,
    -8.099577372548586e-10,
    -2.416344216344865e-10,
    3.541687125466755e-11,
)


@njit(**_JIT)
def mills(y: float) -> float:
    """Mills ratio R(y) = Q(y)/phi(y) = sqrt(pi/2) erfcx(y/sqrt 2) for y >= 0, relative
    error ~3e-16 on [0, 4], ~5e-16 on [4, 8.5], < 6e-15 up to 40 (~5e-15 measured near 40,
    where R ~ 1/y is small against the rounding of the coefficients and of u).

    One polynomial of degree 28 in u = (y - 3)/(y + 3), which maps [0, inf) onto [-1, 1)
    (Boyd's erfcx mapping; R is smooth at u = 1 since R ~ 1/y). Coefficients: interpolation
    at the 29 Chebyshev nodes u_k = cos((2k + 1) pi/58) (computed in double), solved in
    90-digit arithmetic against a reference of R (series for y < 6, Laplace continued
    fraction above; independent of scipy), rounded to double last -- regenerated bit for bit
    by tools/vmath_coefficients.py --fit. Evaluated by Horner (monomial coefficients decay;
    sum |c| = 1.3).
    """
    u = (y - _MILLS_C) / (y + _MILLS_C)
    h = _MILLS[28]
    h = _MILLS[27] + u * h
    h = _MILLS[26] + u * h
    h = _MILLS[25] + u * h
    h = _MILLS[24] + u * h
    h = _MILLS[23] + u * h
    h = _MILLS[22] + u * h
    h = _MILLS[21] + u * h
    h = _MILLS[20] + u * h
    h = _MILLS[19] + u * h
    h = _MILLS[18] + u * h
    h = _MILLS[17] + u * h
    h = _MILLS[16] + u * h
    h = _MILLS[15] + u * h
    h = _MILLS[14] + u * h
    h = _MILLS[13] + u * h
    h = _MILLS[12] + u * h
    h = _MILLS[11] + u * h
    h = _MILLS[10] + u * h
    h = _MILLS[9] + u * h
    h = _MILLS[8] + u * h
    h = _MILLS[7] + u * h
    h = _MILLS[6] + u * h
    h = _MILLS[5] + u * h
    h = _MILLS[4] + u * h
    h = _MILLS[3] + u * h
    h = _MILLS[2] + u * h
    h = _MILLS[1] + u * h
    h = _MILLS[0] + u * h
    return h


@njit(**_JIT)
def phi_q(x: float) -> tuple[float, float]:
    """(phi(x), Q(x)): the standard normal pdf and upper tail P(Z > x), with ONE exp.

    phi = exp(-x^2/2)/sqrt(2 pi) with x^2 split exactly into hi + lo (fma), so the pdf is
    ~1 ulp even at |x| = 8 where a rounded x^2 alone costs 64 ulp; Q = phi R(|x|) for
    x >= 0 and 1 - phi R(|x|) for x < 0, so Q(x) + Q(-x) = 1 up to the last rounding.
    Valid for all x: |x| is clamped to 40, where phi is already 0. NaN -> (NaN, NaN).
    """
    y = abs(x)
    y = _MILLS_YMAX if y > _MILLS_YMAX else y
    sq = y * y
    e = exp2sum(-0.5 * sq, -0.5 * _two_prod_err(y, y, sq))
    pdf = e * _ISQ2PI_HI + e * _ISQ2PI_LO
    p = pdf * mills(y)
    return pdf, (p if x >= 0.0 else 1.0 - p)


# --------------------------------------------------------------------------- normal pdf / tail, |x| <= 8
_NEAR_Y = 8.1  # the fit covers y in [0, 8.1]; the Mills argument is clamped there
_NEAR_C = 5.0
_NEAR_B = 3.234567901234568  # 2 + 2 C / Y: v = B y/(y + C) maps [0, Y] onto [0, 2]
_NEAR = (
    1.2533141373155003,
    -1.5458015267175813,
    1.0194980724706435,
    -0.4531076054781447,
    0.13625174405283103,
    -0.02543881262265691,
    0.001860166414473853,
    0.0003059515545583937,
    -6.587376311285004e-05,
    -4.802419330582775e-06,
    1.8671489714060148e-06,
    6.782693686834808e-08,
    6.609746040790482e-09,
    -2.8373792173847447e-08,
    6.528512992858591e-09,
    -4.764990792274017e-10,
)


@njit(**_JIT)
def mills_near(y: float) -> float:
    """Mills ratio R(y) = Q(y)/phi(y) for 0 <= y <= 8.1 only (garbage beyond), relative error
    <= ~5e-16 for y < 1 and <= ~2e-14 up to 8.1 -- the budget of :func:`phi_q_near`.

    Degree 15 in v = B y/(y + C) (v = 1 + u of :func:`mills`' Moebius map, tuned to [0, 8.1]).
    Why v and not u: at y ~ 0, where Q ~ 1/2 makes Q's 3e-16 ABSOLUTE bound tightest, v is
    small with a small relative error, so the sum is d0 plus small terms (no rounding of u near
    -1 amplified by dR/du). Coefficients: weighted discrete minimax (tolerance ~1e-16 relative
    where Q ~ 1/2, loose to 2e-14 in the tail, where only 1e-13 relative is asked), 90-digit
    arithmetic against the reference of :func:`mills`, rounded to double last. The original
    script is lost: tools/vmath_coefficients.py --fit refits by the same method (Remez,
    tolerance min(1e-16 Q(0)/Q(y), 2e-14)) to a polynomial within the same budget but not
    bit-identical (the committed tuple is kept); --check verifies the committed one.
    Evaluated by Estrin's scheme (shorter dependency chain than Horner: ~0.6 ns/elem less).
    """
    v = (_NEAR_B * y) / (y + _NEAR_C)
    v2 = v * v
    v4 = v2 * v2
    v8 = v4 * v4
    a0 = _NEAR[0] + v * _NEAR[1]
    a1 = _NEAR[2] + v * _NEAR[3]
    a2 = _NEAR[4] + v * _NEAR[5]
    a3 = _NEAR[6] + v * _NEAR[7]
    a4 = _NEAR[8] + v * _NEAR[9]
    a5 = _NEAR[10] + v * _NEAR[11]
    a6 = _NEAR[12] + v * _NEAR[13]
    a7 = _NEAR[14] + v * _NEAR[15]
    b0 = a0 + v2 * a1
    b1 = a2 + v2 * a3
    b2 = a4 + v2 * a5
    b3 = a6 + v2 * a7
    c0 = b0 + v4 * b1
    c1 = b2 + v4 * b3
    return c0 + v8 * c1


@njit(**_JIT)
def phi_q_near(x: float) -> tuple[float, float]:
    """(phi(x), Q(x)) like :func:`phi_q`, but ~35% cheaper and ACCURATE ONLY FOR |x| <= 8:
    there Q is within 3e-16 absolute and 1e-13 relative (measured 2.6e-16 and 1.6e-14), the pdf
    is exactly phi_q's. For |x| > 8.1 the Mills ratio is frozen at R(8.1), so Q = phi(x) R(8.1)
    overestimates the tail (by ~|x|/8.1) but stays finite, in [0, 1], and is 0 / 1 beyond 40.
    NaN -> (NaN, NaN). For callers that mask everything beyond a few standard deviations
    (the particle filter's kernel uses |x| <= 7.5).
    """
    y = abs(x)
    y = _MILLS_YMAX if y > _MILLS_YMAX else y
    sq = y * y
    e = exp2sum(-0.5 * sq, -0.5 * _two_prod_err(y, y, sq))
    pdf = e * _ISQ2PI_HI + e * _ISQ2PI_LO
    ym = _NEAR_Y if y > _NEAR_Y else y
    p = pdf * mills_near(ym)
    return pdf, (p if x >= 0.0 else 1.0 - p)
