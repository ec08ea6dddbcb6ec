"""Regenerate and verify the fitted coefficients and constants of sumo_pf/estimation/pf/vmath.py.

Why: vmath's branch-free normal tail rests on two polynomials (``_MILLS`` for :func:`mills`,
``_NEAR`` for :func:`mills_near`) whose generating scripts were never committed; this script is
their provenance. It (1) refits both from a 90-digit reference of the Mills ratio
R(y) = Q(y)/phi(y) = sqrt(pi/2) erfcx(y/sqrt 2) and compares the result with the committed
tuples bit for bit, (2) checks the constants that are not fitted (exp's Taylor 1/n!, fdlibm's
log coefficients and ln2 split, 1/sqrt(2 pi) as a double-double, the shifts and clamps), and
(3) measures the committed polynomials, in exact arithmetic and in float64 exactly as vmath
evaluates them, against the reference on dense grids, checking the error budgets vmath's
docstrings state.

The fits:

* ``_MILLS``: the interpolant of degree 28 in u = (y - 3)/(y + 3) at the 29 Chebyshev nodes
  of the first kind u_k = cos((2k + 1) pi/58), k = 0..28. The nodes are computed in DOUBLE
  precision (``math.cos``) and then used exactly; the Vandermonde system for the monomial
  coefficients is solved in 90-digit arithmetic against the reference at y_k = 3 (1 + u_k)/
  (1 - u_k), and each coefficient is rounded to the nearest double. This reproduces the
  committed tuple bit for bit (nodes taken to 90 digits instead would differ from it in 9 of
  the highest coefficients, by 1-18 ulps, although both interpolants are equally good).
* ``_NEAR``: degree 15 in v = B y/(y + 5), B = 2 + 2*5/8.1 (v maps [0, 8.1] onto [0, 2]),
  the weighted discrete minimax of the error relative to R, by Remez exchange on 2001
  Chebyshev points in v, with tolerance tol(y) = min(1e-16 * Q(0)/Q(y), 2e-14): 1e-16
  relative where Q ~ 1/2 (i.e. a constant 5e-17 ABSOLUTE error of Q, the tight budget
  there), loosened to 2e-14 relative in the tail (only 1e-13 relative is asked). 90-digit
  arithmetic, each coefficient rounded to double last. The original fit's grid and weights
  are unknown, so this does NOT reproduce the committed tuple bit for bit (only d0 agrees; the
  rest drift apart with the degree); what it shows is that the documented method gives a
  polynomial meeting the same budget. The verdict for ``_NEAR`` is therefore: committed
  tuple within budget AND our refit within budget.

The reference is the one vmath's docstring describes, independent of scipy: for y < 6 the
series R(y) = sqrt(pi/2) e^(y^2/2) - sum_n y^(2n+1)/(2n+1)!! (the erf series; 20 guard digits
for the cancellation), above it Laplace's continued fraction R(y) = 1/(y + 1/(y + 2/(y + ...)))
evaluated backward with the depth doubled until two depths agree. It is cross-checked against
mpmath's own erfc (which, being faster, is the reference of the dense verification grids).

Float64 measurements call vmath's own (numba-compiled) functions; the refitted ``_NEAR`` is
evaluated by a plain-Python replica of ``mills_near``'s Estrin scheme, itself checked to give
bit-identical results to ``mills_near`` on the committed coefficients.

Run from the project root (mpmath is the only dependency beyond the project's own:
``pip install mpmath``); ~20 s on one core, ``--check`` ~10 s:

    python tools/vmath_coefficients.py           # verify, refit, compare (both below)
    python tools/vmath_coefficients.py --check   # verify the committed values only
    python tools/vmath_coefficients.py --fit     # refit, compare, print the tuples

Exit status 0 when every check passes (constants as documented, ``_MILLS`` reproduced bit for
bit, every budget met by the committed polynomials and by the ``_NEAR`` refit), 1 otherwise.
Budgets are the docstrings' figures ("~x" taken as a measurement, so up to ~1.2 x), except
mills' "< 4e-15 up to 40", which is understated (4.7e-15 measured): that band is held to
6e-15 with a printed note. phi_q beyond |x| = 8 is reported as a note, not judged: its error
there comes from exp2sum, not from the coefficients.
The output of a full run is kept in tools/vmath_coefficients.txt.
"""
from __future__ import annotations

import argparse
import math
import random
import struct
import sys
from pathlib import Path
from typing import Callable, Sequence

import mpmath as mp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sumo_pf.estimation.pf import vmath as vm  # noqa: E402

DPS = 90  # working precision of the fits (decimal digits)
CHECK_DPS = 40  # reference precision of the verification grids: ~1e-40, far below 1e-17
SERIES_CF_SWITCH = 6  # the reference: series below, continued fraction above

MILLS_C, MILLS_DEG = 3, 28
NEAR_Y, NEAR_C, NEAR_DEG = mp.mpf("8.1"), 5, 15
NEAR_TOL_CENTRE, NEAR_TOL_TAIL = mp.mpf("1e-16"), mp.mpf("2e-14")
NEAR_GRID = 2000  # Remez grid: NEAR_GRID + 1 Chebyshev points in v on [0, 2]

# mills' float64 budgets: (band, budget, vmath's wording, its literal figure where the budget
# is looser). "~3e-16" is a measurement (3.1e-16 here); "< 4e-15 up to 40" is understated:
# ~4.9e-15 is reached near y = 40, where R ~ 1/y is small against coefficients of size ~1 (the
# coefficients' own rounding gives 1.9e-15 there before any float64 evaluation).
MILLS_BUDGETS = (
    ((0, 4), 3.5e-16, "~3e-16", None),
    ((4, 8.5), 1e-15, "~1e-15", None),
    ((8.5, 40), 6e-15, "< 4e-15", 4e-15),
)

Mpf = mp.mpf
_failures: list[str] = []


def verdict(ok: bool, what: str) -> bool:
    """Print one check's outcome and remember a failure for the exit status."""
    print(f"  [{'ok' if ok else 'FAIL'}] {what}")
    if not ok:
        _failures.append(what)
    return ok


def bits(x: float) -> int:
    """The IEEE bits of a double as an unsigned int."""
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def ulp_diff(a: float, b: float) -> int:
    """Signed distance a - b in units in the last place (ordered bit patterns)."""
    def key(x: float) -> int:
        i = bits(x)
        return i if i < 1 << 63 else (1 << 63) - i
    return key(a) - key(b)


# --------------------------------------------------------------------------- reference
def mills_ref(y: Mpf) -> Mpf:
    """R(y) = Q(y)/phi(y) for y >= 0 at the current precision: series below 6, Laplace's
    continued fraction above (vmath's documented reference, no erfc call)."""
    dps = mp.mp.dps
    if y < SERIES_CF_SWITCH:
        # sum_n y^(2n+1)/(2n+1)!! cancels against sqrt(pi/2) e^(y^2/2): ~y^2/(2 ln 10) digits
        with mp.workdps(dps + 20 + int(y * y / 4.6)):
            y = Mpf(y)
            y2 = y * y
            term, s, n = y, y, 0
            eps = mp.mpf(10) ** -(dps + 25)
            while abs(term) > eps * s:
                n += 1
                term = term * y2 / (2 * n + 1)
                s += term
            r = mp.sqrt(mp.pi / 2) * mp.exp(y2 / 2) - s
        return +r
    with mp.workdps(dps + 10):
        y = Mpf(y)
        eps = mp.mpf(10) ** -(dps + 5)

        def cf(depth: int) -> Mpf:
            t = Mpf(0)
            for k in range(depth, 0, -1):
                t = k / (y + t)
            return 1 / (y + t)

        depth, prev = 64, cf(64)
        while True:
            depth *= 2
            cur = cf(depth)
            if abs(cur - prev) <= eps * cur:
                break
            prev = cur
    return +cur


def mills_erfc(y: Mpf) -> Mpf:
    """R(y) from mpmath's erfc: the cross-check of :func:`mills_ref`, and the fast
    reference of the verification grids."""
    dps = mp.mp.dps
    with mp.workdps(dps + 10 + int(mp.log10(1 + y * y))):  # exp(y^2/2) amplifies y's rounding
        y = Mpf(y)
        r = mp.sqrt(mp.pi / 2) * mp.erfc(y / mp.sqrt(2)) * mp.exp(y * y / 2)
    return +r


def q_ref(x: Mpf) -> Mpf:
    """Q(x) = P(Z > x) = erfc(x/sqrt 2)/2."""
    return mp.erfc(x / mp.sqrt(2)) / 2


def pdf_ref(x: Mpf) -> Mpf:
    """The standard normal pdf."""
    return mp.exp(-x * x / 2) / mp.sqrt(2 * mp.pi)


def check_reference() -> None:
    """mills_ref (series / continued fraction) against mpmath's erfc, at 90 digits."""
    print(f"\nReference: series (y < {SERIES_CF_SWITCH}) / continued fraction vs mpmath erfc, "
          f"{DPS} digits")
    with mp.workdps(DPS):
        ys = [Mpf(k) / 8 for k in range(0, 161)] + [Mpf(y) for y in (5.999, 6, 6.001, 8.1, 40, 4080)]
        worst = max(abs(mills_ref(y) / mills_erfc(y) - 1) for y in ys)
    verdict(worst < Mpf(10) ** -(DPS - 5),
            f"max relative difference {mp.nstr(worst, 3)} on {len(ys)} points in [0, 4080]")


# --------------------------------------------------------------------------- constants
FDLIBM_LOG = {  # e_log.c: value and the hex words of its comments
    "_LN2_HI": 0x3FE62E42FEE00000, "_LN2_LO": 0x3DEA39EF35793C76,
    "_LG1": 0x3FE5555555555593, "_LG2": 0x3FD999999997FA04, "_LG3": 0x3FD2492494229359,
    "_LG4": 0x3FCC71C51D8E78AF, "_LG5": 0x3FC7466496CB03DE, "_LG6": 0x3FC39A09D078C69F,
    "_LG7": 0x3FC2F112DF3E5244,
}


def check_constants() -> None:
    """The constants of vmath that are not fitted: each equals what its comment says."""
    print("\nConstants (not fitted)")
    with mp.workdps(DPS):
        fact_ok = all(getattr(vm, f"_E{n}") == float(1 / mp.factorial(n)) for n in range(3, 16))
        verdict(fact_ok, "exp: _E3.._E15 are 1/n! rounded to double")
        r = mp.log(2) / 2
        verdict(r ** 16 / mp.factorial(16) < Mpf("1e-19"),
                f"exp: Taylor truncation at n = 15, |r| <= ln2/2: "
                f"{mp.nstr(r ** 16 / mp.factorial(16), 2)} < 1e-19 relative")
        verdict(vm._LOG2E == float(1 / mp.log(2)), "exp: _LOG2E = 1/ln2 rounded")
        verdict(vm._SHIFT == 1.5 * 2.0 ** 52 and vm._SHIFT_BITS == bits(vm._SHIFT),
                "exp: _SHIFT = 1.5 2^52, _SHIFT_BITS its bits")
        verdict(float(mp.exp(vm._EXP_LO)) == 0.0 and float(mp.exp(vm._EXP_LO + 1)) > 0.0
                and mp.exp(vm._EXP_HI) > sys.float_info.max
                and mp.exp(vm._EXP_HI - 1) < sys.float_info.max,
                "exp: clamps -746 / 710 are the first integers where exp is 0 / overflows")
        log_ok = all(bits(getattr(vm, k)) == v for k, v in FDLIBM_LOG.items())
        verdict(log_ok, "log: _LN2_HI, _LN2_LO, _LG1.._LG7 have fdlibm e_log.c's bits")
        tz = (bits(vm._LN2_HI) & -bits(vm._LN2_HI)).bit_length() - 1
        verdict(tz >= 11 and vm._LN2_LO == float(mp.log(2) - vm._LN2_HI),
                f"ln2 split: _LN2_HI has {53 - tz} significant bits (k * hi exact for "
                f"|k| < 2^{tz}), _LN2_LO = ln2 - _LN2_HI rounded")
        verdict(vm._SQRTH_BITS == bits(float(mp.sqrt(Mpf(1) / 2)))
                and vm._TWO54 == 2.0 ** 54 and vm._MIN_NORMAL == 2.0 ** -1022,
                "log: _SQRTH_BITS = bits of sqrt(1/2), _TWO54 = 2^54, _MIN_NORMAL = 2^-1022")
        isq = 1 / mp.sqrt(2 * mp.pi)
        hi = float(isq)
        verdict(vm._ISQ2PI_HI == hi and vm._ISQ2PI_LO == float(isq - hi),
                "1/sqrt(2 pi) = _ISQ2PI_HI + _ISQ2PI_LO, mpmath's double-double split")
        verdict(float(pdf_ref(Mpf(vm._MILLS_YMAX))) == 0.0 and vm.vexp(-800.0) == 0.0,
                "_MILLS_YMAX = 40: phi(40) = 0 in float64")
        b = 2 + 2 * Mpf(NEAR_C) / NEAR_Y
        verdict(vm._MILLS_C == MILLS_C and vm._NEAR_C == NEAR_C and vm._NEAR_Y == float(NEAR_Y)
                and vm._NEAR_B == float(b),
                f"maps: _MILLS_C = 3, _NEAR_C = 5, _NEAR_Y = 8.1, _NEAR_B = 2 + 2C/Y rounded "
                f"(= {float(b)!r})")


# --------------------------------------------------------------------------- fits
def solve(a: list[list[Mpf]], b: list[Mpf]) -> list[Mpf]:
    """Solve a x = b at the current precision (LU with partial pivoting)."""
    x = mp.lu_solve(mp.matrix(a), mp.matrix(b))
    return [x[i] for i in range(len(b))]


def horner(c: Sequence[Mpf], t: Mpf) -> Mpf:
    """sum c_k t^k at the current precision."""
    h = Mpf(0)
    for ck in reversed(c):
        h = ck + t * h
    return h


def fit_mills() -> list[float]:
    """_MILLS: interpolation at 29 first-kind Chebyshev nodes in u (double nodes), 90 digits."""
    n = MILLS_DEG + 1
    with mp.workdps(DPS):
        us = [Mpf(math.cos((2 * k + 1) * math.pi / (2 * n))) for k in range(n)]
        c = Mpf(MILLS_C)
        rs = [mills_ref(c * (1 + u) / (1 - u)) for u in us]
        coef = solve([[u ** j for j in range(n)] for u in us], rs)
        resid = max(abs(horner(coef, u) - r) / r for u, r in zip(us, rs))
    print(f"  29 nodes u in [{us[-1]:.6f}, {us[0]:.6f}] (y in [{float(c * (1 + us[-1]) / (1 - us[-1])):.4g}, "
          f"{float(c * (1 + us[0]) / (1 - us[0])):.4g}]), interpolation residual {mp.nstr(resid, 2)}")
    return [float(x) for x in coef]


def near_tol(q: Mpf) -> Mpf:
    """_NEAR's relative tolerance: 1e-16 at Q = 1/2 growing as 1/Q (a constant absolute
    error of Q), capped at 2e-14 in the tail."""
    return min(NEAR_TOL_CENTRE * Mpf(0.5) / q, NEAR_TOL_TAIL)


def fit_near() -> list[float]:
    """_NEAR: weighted discrete minimax of (p(v) - R)/(R tol) by Remez exchange, 90 digits."""
    deg, m = NEAR_DEG, NEAR_GRID
    n = deg + 2  # alternation points
    with mp.workdps(DPS):
        bb = 2 + 2 * Mpf(NEAR_C) / NEAR_Y
        vs = [1 - mp.cos(mp.pi * j / m) for j in range(m + 1)]
        vs[0], vs[-1] = Mpf(0), Mpf(2)
        ys = [NEAR_C * v / (bb - v) for v in vs]
        rs = [mills_ref(y) for y in ys]
        ws = [r * near_tol(q_ref(y)) for r, y in zip(rs, ys)]  # |p - R| <= lam * ws
        ref = [round(m * (1 - math.cos(math.pi * i / (n - 1))) / 2) for i in range(n)]
        for it in range(1, 61):
            a = [[vs[j] ** k for k in range(deg + 1)] + [(-1) ** i * ws[j]] for i, j in enumerate(ref)]
            sol = solve(a, [rs[j] for j in ref])
            coef, lam = sol[:-1], abs(sol[-1])
            e = [(horner(coef, v) - r) / w for v, r, w in zip(vs, rs, ws)]
            emax = max(abs(x) for x in e)
            # the new reference: the extremum of each run of one sign, trimmed to n points
            new, i = [], 0
            while i <= m:
                pos, best = e[i] >= 0, i
                while i <= m and (e[i] >= 0) == pos:
                    best = i if abs(e[i]) > abs(e[best]) else best
                    i += 1
                new.append(best)
            while len(new) > n:
                new.pop(0 if abs(e[new[0]]) < abs(e[new[-1]]) else -1)
            if emax - lam <= Mpf("1e-8") * lam or len(new) < n:
                break
            ref = new
    print(f"  Remez on {m + 1} points in v: {it} iterations, levelled weighted error "
          f"{mp.nstr(lam, 6)} (max on the grid {mp.nstr(emax, 6)}), i.e. relative error "
          f"<= {mp.nstr(lam * NEAR_TOL_CENTRE, 3)} at y = 0 and {mp.nstr(lam * NEAR_TOL_TAIL, 3)} "
          f"in the tail, before rounding")
    verdict(len(new) >= n and emax - lam <= Mpf("1e-6") * lam, "Remez exchange converged")
    return [float(x) for x in coef]


def compare(name: str, fitted: Sequence[float], committed: Sequence[float]) -> bool:
    """Print the ulp differences of a refit from the committed tuple."""
    d = [ulp_diff(f, c) for f, c in zip(fitted, committed)]
    ndiff = sum(x != 0 for x in d)
    same = ndiff == 0 and len(fitted) == len(committed)
    if same:
        print(f"  {name}: all {len(d)} coefficients identical to the committed ones (bit for bit)")
    else:
        print(f"  {name}: {ndiff} of {len(d)} coefficients differ; ulps (refit - committed):")
        for k, (x, f, c) in enumerate(zip(d, fitted, committed)):
            print(f"    {k:2d}  {x:+d} ulp  ((refit - committed)/|committed| = {(f - c) / abs(c):+.1e})")
    return same


def print_tuple(name: str, coef: Sequence[float]) -> None:
    """The tuple as written in vmath.py."""
    print(f"{name} = (")
    for x in coef:
        print(f"    {x!r},")
    print(")")


# --------------------------------------------------------------------------- float64 replicas
def mills_near_py(y: float, c: Sequence[float]) -> float:
    """vmath.mills_near's float64 operations, in the same order, for any coefficients."""
    v = (vm._NEAR_B * y) / (y + vm._NEAR_C)
    v2 = v * v
    v4 = v2 * v2
    v8 = v4 * v4
    a = [c[2 * i] + v * c[2 * i + 1] for i in range(8)]
    b0, b1, b2, b3 = a[0] + v2 * a[1], a[2] + v2 * a[3], a[4] + v2 * a[5], a[6] + v2 * a[7]
    return (b0 + v4 * b1) + v8 * (b2 + v4 * b3)


def phi_q_near_py(x: float, c: Sequence[float]) -> tuple[float, float]:
    """vmath.phi_q_near with the Mills polynomial replaced by :func:`mills_near_py`."""
    pdf, _ = vm.phi_q_near(x)
    y = min(abs(x), vm._NEAR_Y)
    p = pdf * mills_near_py(y, c)
    return pdf, (p if x >= 0.0 else 1.0 - p)


# --------------------------------------------------------------------------- verification
class Grid:
    """Dense points y >= 0 (doubles) with the reference R, Q, phi at each."""

    def __init__(self, lo: float, hi: float, step: float, n_random: int, seed: int) -> None:
        k0, k1 = round(lo / step), round(hi / step)
        pts = {k * step for k in range(k0, k1 + 1)}
        rng = random.Random(seed)
        pts |= {rng.uniform(lo, hi) for _ in range(n_random)}
        self.y = sorted(pts)
        with mp.workdps(CHECK_DPS):
            self.q = [q_ref(Mpf(y)) for y in self.y]
            self.pdf = [pdf_ref(Mpf(y)) for y in self.y]
            self.r = [q / p if p > 0 else mills_erfc(Mpf(y)) for y, q, p in zip(self.y, self.q, self.pdf)]


def max_err(pairs: Sequence[tuple[float, Mpf, Mpf]], lo: float, hi: float) -> tuple[float, float]:
    """(max |got - ref|/|ref|, max |got - ref|) over the points with lo <= y <= hi."""
    rel = ab = 0.0
    for y, got, ref in pairs:
        if lo <= y <= hi:
            d = abs(Mpf(got) - ref)
            ab = max(ab, float(d))
            rel = max(rel, float(d / abs(ref)))
    return rel, ab


def check_poly_exact(name: str, f: Callable[[Mpf], Mpf], ys: Sequence[float],
                     rs: Sequence[Mpf], bands: Sequence[tuple[float, float]]) -> None:
    """The approximation error alone: the double coefficients summed exactly."""
    with mp.workdps(CHECK_DPS):
        pairs = [(y, f(Mpf(y)), r) for y, r in zip(ys, rs)]
        for lo, hi in bands:
            rel, _ = max_err(pairs, lo, hi)
            print(f"    {name} exact sum, y in [{lo:g}, {hi:g}]: R relative {rel:.2e}")


def check_budget(label: str, got: float, budget: float, doc: str = "",
                 doc_value: float | None = None) -> None:
    """One measured figure against its budget; ``doc`` is vmath's wording of it, and a
    figure above ``doc_value`` (the docstring's literal number, where the budget is looser
    because that number is understated) gets a note."""
    verdict(got <= budget, f"{label}: {got:.2e} <= {budget:.1e}" + (f"  (vmath: {doc})" if doc else ""))
    if doc_value is not None and got > doc_value:
        note(f"{label}: {got:.2e} exceeds the {doc_value:.0e} vmath.py's docstring states")


def note(what: str) -> None:
    """A finding that does not affect the verdict."""
    print(f"  [note] {what}")


def verify_mills(lo_grid: Grid, hi_grid: Grid) -> None:
    """mills / phi_q: committed _MILLS in exact and float64 evaluation, and Q from phi_q."""
    print("\n_MILLS / mills / phi_q (committed coefficients)")
    with mp.workdps(CHECK_DPS):
        cm = [Mpf(x) for x in vm._MILLS]
        c3 = Mpf(MILLS_C)

        def exact(y: Mpf) -> Mpf:
            return horner(cm, (y - c3) / (y + c3))
        print(f"    sum |c| = {sum(abs(x) for x in vm._MILLS):.3f}")
        ys = lo_grid.y + hi_grid.y
        rs = lo_grid.r + hi_grid.r
        check_poly_exact("mills", exact, ys, rs, [(0, 4), (4, 8.5), (8.5, 40)])
        pairs = [(y, vm.mills(y), r) for y, r in zip(ys, rs)]
        for (lo, hi), budget, doc, doc_value in MILLS_BUDGETS:
            check_budget(f"mills float64, y in [{lo:g}, {hi:g}]: R relative",
                         max_err(pairs, lo, hi)[0], budget, doc, doc_value)
        # phi_q on both signs; relative figures only where Q and phi are normal doubles
        pdfs, qs = [], []
        for y, q, p in zip(ys, lo_grid.q + hi_grid.q, lo_grid.pdf + hi_grid.pdf):
            for x in ((y, -y) if y > 0 else (y,)):
                got_pdf, got_q = vm.phi_q(x)
                qx = q if x >= 0 else 1 - q
                pdfs.append((abs(x), got_pdf, p))
                qs.append((abs(x), got_q, qx, x))
        rel_pdf8 = max_err(pdfs, 0, 8)[0]
        check_budget("phi_q pdf relative, |x| <= 8", rel_pdf8, 4e-16, "<= 4e-16")
        rel8, ab8 = max_err([(y, g, q) for y, g, q, _ in qs], 0, 8)
        print(f"    phi_q Q on [-8, 8]: absolute {ab8:.2e}, relative {rel8:.2e}")
        check_budget("phi_q Q relative, |x| <= 8", rel8, 1e-15, "~1e-15")
        # beyond 8: relative figures only where the reference is a normal double (|x| < ~37.5)
        normal = Mpf(2.0 ** -1022)
        rel_pdf = max(float(abs(Mpf(g) - p) / p) for y, g, p in pdfs if y > 8 and p > normal)
        relt = max(float(abs(Mpf(g) - q) / q) for y, g, q, x in qs if x > 8 and q > normal)
        print(f"    phi_q for 8 < |x| < 37.5: pdf relative {rel_pdf:.2e}, Q relative {relt:.2e}")
        if rel_pdf > 4e-16 or relt > 1.25e-15:
            note("vmath.py's module docstring claims pdf <= 4e-16 and Q ~1e-15 relative 'for "
                 "every x'; beyond |x| ~ 8 both grow, the pdf because exp2sum adds the tail xl "
                 "as xl (1 + r) instead of xl e^r (xl ~ ulp(x^2)/4 is ~5e-14 at |x| = 35), Q "
                 "also by mills' error -- not a coefficient matter, so not in the verdict")


def verify_near(coef: Sequence[float], name: str, grid: Grid, own: bool) -> None:
    """mills_near / phi_q_near with the given coefficients (float64 via vmath or replica)."""
    print(f"\n{name}: mills_near / phi_q_near")
    with mp.workdps(CHECK_DPS):
        cm = [Mpf(x) for x in coef]
        bb = Mpf(vm._NEAR_B)
        pts = [(y, r) for y, r in zip(grid.y, grid.r) if y <= float(NEAR_Y)]

        def exact(y: Mpf) -> Mpf:
            return horner(cm, bb * y / (y + NEAR_C))
        check_poly_exact("mills_near", exact, [y for y, _ in pts], [r for _, r in pts],
                         [(0, 1), (1, 8.1)])
        if own:
            f64 = [mills_near_py(y, coef) for y, _ in pts]
        else:
            f64 = [vm.mills_near(y) for y, _ in pts]
            same = all(a == mills_near_py(y, coef) for a, (y, _) in zip(f64, pts))
            verdict(same, "the Python Estrin replica equals vmath.mills_near bit for bit")
        pairs = [(y, g, r) for g, (y, r) in zip(f64, pts)]
        check_budget("mills_near float64, y in [0, 1]: R relative", max_err(pairs, 0, 1)[0],
                     5e-16, "<= ~5e-16")
        check_budget("mills_near float64, y in [1, 8.1]: R relative", max_err(pairs, 1, 8.1)[0],
                     2e-14, "<= ~2e-14")
        qs = []
        for y, q in zip(grid.y, grid.q):
            if y > 8:
                continue
            for x in ((y, -y) if y > 0 else (y,)):
                got = phi_q_near_py(x, coef)[1] if own else vm.phi_q_near(x)[1]
                qs.append((y, got, q if x >= 0 else 1 - q))
        rel, ab = max_err(qs, 0, 8)
        check_budget("phi_q_near Q absolute, |x| <= 8", ab, 3e-16, "within 3e-16")
        check_budget("phi_q_near Q relative, |x| <= 8", rel, 1e-13, "within 1e-13")
        if not own:
            same = all(vm.phi_q_near(x)[0] == vm.phi_q(x)[0] for x in (0.0, 0.3, -1.7, 5.5, -7.99, 8.0))
            verdict(same, "phi_q_near's pdf is phi_q's")


def main() -> int:
    """Parse the options, run the sections, print the verdict; the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--check", action="store_true", help="verify the committed values only")
    g.add_argument("--fit", action="store_true", help="refit and compare, print the tuples")
    args = ap.parse_args()
    do_check, do_fit = not args.fit, not args.check
    print(f"vmath coefficients: {'verify' if do_check else ''}{' + ' if do_check and do_fit else ''}"
          f"{'refit' if do_fit else ''} (mpmath {mp.__version__}, numba "
          f"{'on' if vm.HAVE_NUMBA else 'off'})")
    check_reference()
    near_fit: list[float] | None = None
    grid = None
    if do_check:
        check_constants()
        print("\nReference grids (mpmath erfc, 40 digits)")
        grid = Grid(0.0, 8.1, 2.0 ** -10, 4000, 1)
        tail = Grid(8.1 + 2.0 ** -7, 40.0, 2.0 ** -7, 2000, 2)
        print(f"  {len(grid.y)} points y in [0, 8.1], {len(tail.y)} in (8.1, 40] "
              f"(plus their negatives for Q)")
        verify_mills(grid, tail)
        verify_near(vm._NEAR, "_NEAR (committed coefficients)", grid, own=False)
    if do_fit:
        print(f"\nRefit _MILLS: degree {MILLS_DEG} in u = (y - {MILLS_C})/(y + {MILLS_C}), "
              f"interpolation at Chebyshev nodes of the first kind, {DPS} digits")
        mills_fit = fit_mills()
        verdict(compare("_MILLS", mills_fit, vm._MILLS), "_MILLS reproduced bit for bit")
        print(f"\nRefit _NEAR: degree {NEAR_DEG} in v = B y/(y + {NEAR_C}) on [0, {NEAR_Y}], weighted "
              f"minimax, tolerance min(1e-16 Q(0)/Q(y), 2e-14) relative, {DPS} digits")
        near_fit = fit_near()
        compare("_NEAR", near_fit, vm._NEAR)
        if grid is None:
            grid = Grid(0.0, 8.1, 2.0 ** -10, 4000, 1)
        verify_near(near_fit, "_NEAR (this refit)", grid, own=True)
        print("\nThe refitted tuples, in vmath.py's format:")
        print_tuple("_MILLS", mills_fit)
        print_tuple("_NEAR", near_fit)
    print()
    if _failures:
        print(f"VERDICT: FAIL ({len(_failures)} check(s)): " + "; ".join(_failures))
        return 1
    done = (["committed constants and budgets verified"] if do_check else []) + (
        ["_MILLS reproduced bit for bit, _NEAR refit within budget"] if do_fit else [])
    print("VERDICT: OK -- " + "; ".join(done))
    return 0


if __name__ == "__main__":
    sys.exit(main())
