"""vmath's branch-free exp / log / normal tail: accuracy against numpy, a long-double truth
and an independent 90-digit decimal reference; special values; Q's symmetry; and that the
primitives vectorise (packed AVX instructions in the loop) without changing any value.

Measured (1e7 points; tools/vmath_coefficients.py --check repeats the polynomial part): vexp <= 0.529 ulp of the truth
(numpy's own AVX-512 exp: 0.72 ulp, so the two differ by 1 ulp on 4.7% of points, i.e.
2.2e-16 relative where the mantissa is near 1); vlog <= 0.90 ulp (numpy 0.62);
phi_q: pdf <= 3.3e-16 relative, Q <= 1.4e-16 absolute and 5.8e-16 relative on [-8, 8]
(scipy's erfc itself is 1.1e-14 off near x = 7.9).
phi_q_near (only for |x| <= 8; 29575 points vs the decimal truth):
Q <= 2.6e-16 absolute, 1.6e-14 relative; pdf identical to phi_q's.
"""
from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
import scipy.special as sp

from sumo_pf.jit import njit
from sumo_pf.estimation.pf import vmath as vm

pytestmark = pytest.mark.slow  # accuracy against 90-digit truths: seconds per test

LD = np.longdouble
HAVE_LONG_DOUBLE = np.finfo(LD).nmant >= 63  # x86 80-bit: a truth ~2^11 times finer than double
needs_ld = pytest.mark.skipif(not HAVE_LONG_DOUBLE, reason="long double is not extended precision")

# caller loops use error_model="numpy" as the kernels do: the inlined divisions then carry
# no ZeroDivisionError branch, which would stop vectorisation
_LOOP = dict(error_model="numpy", cache=False)


@njit(**_LOOP)
def _map_exp(x, out):  # type: ignore[no-untyped-def]
    for j in range(x.size):
        out[j] = vm.vexp(x[j])


@njit(**_LOOP)
def _map_log(x, out):  # type: ignore[no-untyped-def]
    for j in range(x.size):
        out[j] = vm.vlog(x[j])


@njit(**_LOOP)
def _map_pq(x, p, q):  # type: ignore[no-untyped-def]
    for j in range(x.size):
        a, b = vm.phi_q(x[j])
        p[j] = a
        q[j] = b


@njit(**_LOOP)
def _map_pq_sum(x, out):  # type: ignore[no-untyped-def]
    for j in range(x.size):
        a, b = vm.phi_q(x[j])
        out[j] = a + b


@njit(**_LOOP)
def _map_pqn(x, p, q):  # type: ignore[no-untyped-def]
    for j in range(x.size):
        a, b = vm.phi_q_near(x[j])
        p[j] = a
        q[j] = b


@njit(**_LOOP)
def _map_pqn_sum(x, out):  # type: ignore[no-untyped-def]
    for j in range(x.size):
        a, b = vm.phi_q_near(x[j])
        out[j] = a + b


@njit(**_LOOP)
def _one(kind, v):  # type: ignore[no-untyped-def]
    """One scalar call, outside any loop (the non-vectorised code path)."""
    if kind == 0:
        return vm.vexp(v), 0.0
    if kind == 1:
        return vm.vlog(v), 0.0
    if kind == 3:
        return vm.phi_q_near(v)
    return vm.phi_q(v)


@njit(**_LOOP)
def _bits(x):  # type: ignore[no-untyped-def]
    i = vm.f64_to_i64(x)
    return i, vm.i64_to_f64(i)


def vexp(x):
    out = np.empty_like(x)
    _map_exp(x, out)
    return out


def vlog(x):
    out = np.empty_like(x)
    _map_log(x, out)
    return out


def phi_q(x):
    p, q = np.empty_like(x), np.empty_like(x)
    _map_pq(x, p, q)
    return p, q


def phi_q_near(x):
    p, q = np.empty_like(x), np.empty_like(x)
    _map_pqn(x, p, q)
    return p, q


def _ulp_err(got: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """|got - truth| in units of the spacing of doubles at the truth."""
    return np.abs((got.astype(LD) - truth) / np.spacing(np.abs(truth.astype(np.float64))).astype(LD)).astype(float)


def _ulp_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """How many doubles apart a and b are (same sign assumed)."""
    return np.abs(a.view(np.int64) - b.view(np.int64))


# --------------------------------------------------------------------------- decimal truth
getcontext().prec = 90
_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494459230781640628620899862803482534211706798")
_SQRT_2PI = (2 * _PI).sqrt()


def _mills_dec(y: float) -> Decimal:
    """Q(y)/phi(y) to ~50 digits: Phi's power series below 6, Laplace's continued fraction above."""
    yd = Decimal(y)
    if y >= 6:
        f = yd
        for n in range(3000, 0, -1):
            f = yd + n / f
        return 1 / f
    y2, term, n = yd * yd, yd, 0
    s = term
    while term > Decimal(10) ** -60 * s or n <= y2:
        n += 1
        term = term * y2 / (2 * n + 1)
        s += term
    return _SQRT_2PI * (y2 / 2).exp() / 2 - s


def _q_dec(x: float) -> Decimal:
    y = abs(x)
    q = (-(Decimal(y) ** 2) / 2).exp() / _SQRT_2PI * _mills_dec(y)
    return q if x >= 0 else 1 - q


# --------------------------------------------------------------------------- bit casts
def test_bit_casts_match_numpy_views() -> None:
    for v in [0.0, -0.0, 1.0, -2.5, 5e-324, np.inf, -np.inf, 1.7976931348623157e308, math.pi]:
        i, back = _bits(v)
        assert i == int(np.float64(v).view(np.int64))
        assert np.float64(back).view(np.int64) == np.float64(v).view(np.int64)


# --------------------------------------------------------------------------- exp
@needs_ld
@pytest.mark.parametrize("lo, hi", [(-708.0, 709.0), (-50.0, 0.0)])
def test_vexp_accuracy(lo: float, hi: float) -> None:
    x = np.random.default_rng(11).uniform(lo, hi, 2_000_000)
    got = vexp(x)
    truth = np.exp(x.astype(LD))
    assert np.abs((got - truth) / truth).astype(float).max() <= 2e-16
    assert _ulp_err(got, truth).max() <= 0.55  # nearly correctly rounded
    assert _ulp_dist(got, np.exp(x)).max() <= 1  # numpy's exp is itself up to 0.72 ulp off


def test_vexp_special_values_and_extremes() -> None:
    x = np.array([0.0, -0.0, 1.0, -1.0, np.log(2.0), 709.78, 709.79, 710.0, 1e300, np.inf,
                  -708.3, -720.0, -745.1, -745.2, -746.0, -1e300, -np.inf, np.nan])
    got = vexp(x)
    with np.errstate(over="ignore"):
        ref = np.exp(x)
    assert got[0] == 1.0 and got[1] == 1.0
    assert np.array_equal(np.isnan(got), np.isnan(ref)) and np.array_equal(np.isinf(got), np.isinf(ref))
    normal = np.isfinite(ref) & (ref >= np.finfo(float).tiny)
    assert (_ulp_dist(got[normal], ref[normal]) <= 1).all()
    sub = np.isfinite(ref) & (ref < np.finfo(float).tiny)  # subnormal results: within one step
    assert (np.abs(got[sub] - ref[sub]) <= 5e-324).all()
    assert got[-2] == 0.0 and got[-3] == 0.0 and got[-4] == 0.0 and got[-5] == 0.0


# --------------------------------------------------------------------------- log
@needs_ld
def test_vlog_accuracy() -> None:
    rng = np.random.default_rng(12)
    for x in (np.exp(rng.uniform(np.log(1e-300), np.log(1e300), 1_000_000)),
              1.0 + rng.uniform(-0.3, 0.42, 1_000_000),  # the whole reduced interval
              1.0 + rng.uniform(-1e-6, 1e-6, 200_000)):
        got = vlog(x)
        truth = np.log(x.astype(LD))
        assert np.abs((got - truth) / truth).astype(float).max() <= 2.5e-16
        assert np.abs((got - np.log(x)) / np.log(x)).max() <= 2.5e-16
        assert _ulp_err(got, truth).max() < 1.0  # fdlibm's bound


def test_vlog_special_values_and_subnormals() -> None:
    x = np.array([1.0, 0.0, -0.0, -1.0, -np.inf, np.inf, np.nan, 2.0 ** -1074, 1e-310,
                  2.2250738585072014e-308, 1.7976931348623157e308, 2.0 ** 600, 0.5])
    got = vlog(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = np.log(x)
    assert got[0] == 0.0
    assert got[1] == -np.inf and got[2] == -np.inf and np.isnan(got[3]) and np.isnan(got[4])
    assert got[5] == np.inf and np.isnan(got[6])
    f = np.isfinite(ref) & (ref != 0)
    assert (np.abs((got[f] - ref[f]) / ref[f]) <= 2.5e-16).all()


# --------------------------------------------------------------------------- phi, Q
@needs_ld
def test_phi_q_dense_grid_against_long_double_and_scipy() -> None:
    x = np.linspace(-8.0, 8.0, 800_001)
    p, q = phi_q(x)
    pt = np.exp(-(x.astype(LD) ** 2) / 2) / np.sqrt(2 * np.pi * LD(1))
    assert np.abs((p - pt) / pt).astype(float).max() <= 4e-16
    ref = 0.5 * sp.erfc(x / np.sqrt(2.0))
    # scipy is the looser party here (erfc 1.1e-14 relative off near 7.9, ~1.7e-16 absolute
    # near 0): the tight checks are against the decimal truth below
    assert np.abs(q - ref).max() <= 3e-16
    m = ref > 1e-300
    assert (np.abs(q - ref)[m] / ref[m]).max() <= 2e-14


def test_q_against_decimal_truth() -> None:
    x = np.concatenate([np.linspace(-8.0, 8.0, 801), np.random.default_rng(13).uniform(-8, 8, 400)])
    _, q = phi_q(x)
    truth = [_q_dec(float(v)) for v in x]
    ab = np.array([float(abs(Decimal(g) - t)) for g, t in zip(q, truth)])
    rel = np.array([float(abs(Decimal(g) - t) / t) for g, t in zip(q, truth)])
    assert ab.max() <= 2e-16
    assert rel.max() <= 1e-15


def test_q_beyond_eight_and_limits() -> None:
    x = np.linspace(8.0, 37.0, 59)  # Q(37.5) is subnormal: fewer bits by design of float64
    _, q = phi_q(x)
    rel = np.array([float(abs(Decimal(g) - _q_dec(float(v))) / _q_dec(float(v))) for g, v in zip(q, x)])
    assert rel.max() <= 1e-14
    p, q = phi_q(np.array([40.0, 1e300, np.inf, -40.0, -np.inf, np.nan]))
    assert np.array_equal(p[:5], np.zeros(5))
    assert np.array_equal(q[:5], [0.0, 0.0, 0.0, 1.0, 1.0])
    assert np.isnan(p[5]) and np.isnan(q[5])


def test_q_symmetry_and_shape() -> None:
    x = np.linspace(0.0, 9.0, 300_001)
    p, q = phi_q(x)
    pn, qn = phi_q(-x)
    assert np.array_equal(p, pn)  # phi is even by construction
    assert np.abs((q + qn) - 1.0).max() <= 2e-16
    assert abs(q[0] - 0.5) <= 1.2e-16
    assert (np.diff(q) <= 0).all() and (np.diff(qn) >= 0).all()  # monotone, no wiggles at 1 ulp


# --------------------------------------------------------------------------- phi_q_near
def test_phi_q_near_against_decimal_truth() -> None:
    """The contract on [-8, 8]: |Q - Q_true| <= 3e-16 and relative <= 1e-13. The absolute bound
    binds where Q ~ 1/2, so |x| < 1 is sampled densely (measured: 2.6e-16 abs, 1.6e-14 rel)."""
    rng = np.random.default_rng(16)
    x = np.concatenate([np.linspace(-8.0, 8.0, 801), rng.uniform(-8, 8, 300), rng.uniform(-1, 1, 600),
                        [0.0, -0.0, 8.0, -8.0]])
    _, q = phi_q_near(x)
    truth = [_q_dec(float(v)) for v in x]
    ab = np.array([float(abs(Decimal(g) - t)) for g, t in zip(q, truth)])
    rel = np.array([float(abs(Decimal(g) - t) / t) for g, t in zip(q, truth)])
    assert ab.max() <= 3e-16
    assert rel.max() <= 1e-13


def test_phi_q_near_dense_grid_matches_phi_q() -> None:
    """pdf bit-identical to phi_q's (same code path); Q within both error budgets of phi_q (which
    is itself <= 2e-16 absolute, 1e-15 relative of the truth) on a dense grid."""
    x = np.linspace(-8.0, 8.0, 400_001)
    p, q = phi_q_near(x)
    p0, q0 = phi_q(x)
    assert np.array_equal(p, p0)
    assert np.abs(q - q0).max() <= 5e-16
    assert (np.abs(q - q0) / q0).max() <= 1e-13


def test_phi_q_near_symmetry_shape_and_outside() -> None:
    x = np.linspace(0.0, 8.0, 200_001)
    p, q = phi_q_near(x)
    pn, qn = phi_q_near(-x)
    assert np.array_equal(p, pn)
    # x[0] = 0 and -x[0] = -0.0 are the same point (Q = 0.5 + 1 ulp both times): skip it
    assert np.abs((q[1:] + qn[1:]) - 1.0).max() <= 2e-16
    assert abs(q[0] - 0.5) <= 2.3e-16
    assert (np.diff(q) <= 0).all() and (np.diff(qn) >= 0).all()
    # outside [-8, 8] only "finite, in [0, 1]" is promised; 0 / 1 once phi underflows; NaN stays NaN
    xo = np.concatenate([np.linspace(8.0, 60.0, 521), -np.linspace(8.0, 60.0, 521), [1e300, np.inf, -np.inf]])
    po, qo = phi_q_near(xo)
    assert np.isfinite(po).all() and np.isfinite(qo).all() and (qo >= 0).all() and (qo <= 1).all()
    assert (qo[np.abs(xo) >= 40] == (xo[np.abs(xo) >= 40] < 0)).all()
    pnan, qnan = phi_q_near(np.array([np.nan]))
    assert np.isnan(pnan[0]) and np.isnan(qnan[0])


# --------------------------------------------------------------------------- vectorisation
def _host_has_avx2() -> bool:
    import llvmlite.binding as llvm
    return bool(llvm.get_host_cpu_features().get("avx2", False))


@pytest.mark.skipif(not _host_has_avx2(), reason="needs an AVX2 host")
@pytest.mark.parametrize("fn", [_map_exp, _map_log, _map_pq_sum, _map_pqn_sum], ids=["vexp", "vlog", "phi_q", "phi_q_near"])
def test_loops_vectorise(fn) -> None:
    x = np.linspace(0.1, 5.0, 64)
    fn(x, np.empty_like(x))
    asm = fn.inspect_asm(fn.signatures[0])
    packed = [ln for ln in asm.splitlines() if "pd\t" in ln and ("%ymm" in ln or "%zmm" in ln)]
    arith = [ln for ln in packed if any(op in ln for op in ("vmulpd", "vaddpd", "vsubpd", "vfmadd", "vfmsub"))]
    assert len(arith) >= 10, "the loop body was not vectorised"
    assert "call" not in "".join(ln for ln in asm.splitlines() if "exp" in ln or "log" in ln)


def test_vectorised_equals_scalar() -> None:
    rng = np.random.default_rng(14)
    xe = np.concatenate([rng.uniform(-750, 712, 3000), [np.nan, np.inf, -np.inf, 0.0]])
    xl = np.concatenate([np.exp(rng.uniform(-745, 709, 3000)), [0.0, -1.0, np.nan, np.inf, 5e-324]])
    xq = np.concatenate([rng.uniform(-12, 12, 3000), [0.0, -0.0, np.nan, np.inf, -np.inf]])
    for kind, x, vec in ((0, xe, vexp(xe)), (1, xl, vlog(xl)), (2, xq, phi_q(xq)[1])):
        one = np.array([_one(kind, float(v))[1 if kind == 2 else 0] for v in x])
        assert np.array_equal(vec.view(np.int64), one.view(np.int64))
    ps = np.array([_one(2, float(v))[0] for v in xq])
    assert np.array_equal(phi_q(xq)[0].view(np.int64), ps.view(np.int64))
    pn, qn = phi_q_near(xq)
    one = np.array([_one(3, float(v)) for v in xq])
    assert np.array_equal(pn.view(np.int64), one[:, 0].view(np.int64))
    assert np.array_equal(qn.view(np.int64), one[:, 1].view(np.int64))
