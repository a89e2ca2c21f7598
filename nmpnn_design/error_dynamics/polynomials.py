"""Exact polynomials: coefficients read exactly, the x = ω² forms of Re/Im G(jω) with certified real roots on
[0, ∞), and the Routh–Hurwitz test in rationals.

Everything that is *decided* here is decided in exact rational arithmetic (python-flint ``fmpq_poly``) or by
rigorous root isolation (flint's certified ``complex_roots``, whose real roots carry an exactly zero imaginary
part); a frequency grid is never used to decide anything.

Coefficients are read exactly: ints and :class:`fractions.Fraction` as they are, floats as the shortest decimal
that round-trips (``0.1`` is read as 1/10, the number the user typed), so the paper's printed design is analysed
exactly as printed.  Polynomials are given highest power first, as in MATLAB/python-control."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from fractions import Fraction
from typing import Optional

import flint
import numpy as np

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.validate import check_degree
from ..core.verdict import Brief, Verdict
from ..proofs.exact import fraction_of_decimal, fraction_of_fmpq

__all__ = ["exact_number", "as_poly", "to_fmpq", "from_fmpq", "degree", "poly_floats", "poly_str", "integer_poly", "roots", "roots_float", "even_odd_parts", "X", "real_part_numerator", "imag_part_numerator", "magnitude_squared", "evaluate", "HalflineRoot", "halfline_roots", "leading", "positive_on_halfline", "nonnegative_on_halfline", "HalflineMinimum", "ratio_minimum", "HurwitzResult", "routh_column", "hurwitz_test"]


Poly = tuple  # tuple of Fraction, highest power first, no leading zeros (() is the zero polynomial)

# ----------------------------------------------------------------------------------------
# exact coefficients and conversions
# ----------------------------------------------------------------------------------------


def exact_number(value, name: str) -> Fraction:
    """Read one coefficient exactly (floats as their shortest round-trip decimal)."""
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"coefficient {value!r} is a boolean, not a number", name)
    if isinstance(value, Fraction):
        return value
    if isinstance(value, numbers.Integral):
        return Fraction(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if not math.isfinite(x):
            raise InputError(f"coefficient {x!r} is not finite", name)
        return fraction_of_decimal(x)
    if isinstance(value, str):
        try:
            x = Fraction(value.strip())
        except (ValueError, ZeroDivisionError):
            raise InputError(f"coefficient {value!r} is not a number", name) from None
        return x
    raise InputError(f"coefficient {value!r} of type {type(value).__name__} is not a real number",
                     name)


def as_poly(coeffs, name: str, allow_zero: bool = False) -> Poly:
    """Exact polynomial from a coefficient sequence (highest power first).

    Leading zeros are dropped.  Raises :class:`InputError` (naming ``name``) on
    non-numbers, NaN/inf, an empty list or, unless ``allow_zero``, the zero polynomial.
    """
    if isinstance(coeffs, (str, bytes)) or not hasattr(coeffs, "__iter__"):
        if isinstance(coeffs, numbers.Real) and not isinstance(coeffs, bool):
            coeffs = [coeffs]
        else:
            raise InputError(f"expected a list of coefficients (highest power first), "
                             f"got {coeffs!r}", name)
    arr = np.asarray(coeffs, dtype=object)
    if arr.ndim != 1 or arr.size == 0:
        raise InputError(f"expected a non-empty 1-D coefficient list, got shape {arr.shape}", name)
    check_degree(arr.size - 1, name)
    poly = [exact_number(c, name) for c in arr.tolist()]
    while poly and poly[0] == 0:
        poly.pop(0)
    if not poly and not allow_zero:
        raise InputError("the zero polynomial is not allowed here", name)
    return tuple(poly)


def to_fmpq(poly: Poly) -> flint.fmpq_poly:
    """Exact flint polynomial (flint stores the lowest power first)."""
    return flint.fmpq_poly([flint.fmpq(c.numerator, c.denominator) for c in reversed(poly)])


def from_fmpq(p: flint.fmpq_poly) -> Poly:
    """Inverse of :func:`to_fmpq`."""
    return tuple(fraction_of_fmpq(c) for c in reversed(p.coeffs()))


def degree(poly: Poly) -> int:
    """Degree (``-1`` for the zero polynomial)."""
    return len(poly) - 1


def poly_floats(poly: Poly) -> np.ndarray:
    """Float coefficients, highest power first."""
    return np.array([float(c) for c in poly], dtype=float)


def poly_str(poly: Poly, var: str = "s", digits: int = 6) -> str:
    """Readable rendering, e.g. ``18 s^2 + 16 s + 12``."""
    if not poly:
        return "0"
    terms = []
    n = degree(poly)
    for k, c in enumerate(poly):
        if c == 0:
            continue
        power = n - k
        mag = abs(c)
        text = f"{float(mag):.{digits}g}"
        if power and mag == 1:
            text = ""
        mono = "" if power == 0 else (var if power == 1 else f"{var}^{power}")
        term = (text + (" " if text and mono else "") + mono) or "1"
        terms.append(("-" if c < 0 else "+", term))
    out = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    for sign, term in terms[1:]:
        out += f" {sign} {term}"
    return out


def integer_poly(p: flint.fmpq_poly) -> flint.fmpz_poly:
    """Same roots, integer coefficients (p times its common denominator)."""
    return flint.fmpz_poly([int(c) for c in (p * p.denom()).coeffs()]) if p.degree() >= 0 \
        else flint.fmpz_poly([])


def roots(poly: Poly) -> list:
    """Rigorously isolated complex roots as ``(acb, multiplicity)`` pairs.

    Real roots carry an imaginary part that is exactly zero (flint's certified
    root isolation of each squarefree factor).
    """
    p = integer_poly(to_fmpq(poly))
    if p.degree() < 1:
        return []
    return p.complex_roots()


def roots_float(poly: Poly) -> np.ndarray:
    """Roots as complex floats (midpoints of the rigorous enclosures), with multiplicity."""
    out = []
    for z, m in roots(poly):
        out.extend([complex(float(z.real), float(z.imag))] * m)
    return np.array(out, dtype=complex)


# ----------------------------------------------------------------------------------------
# x = omega^2 forms
# ----------------------------------------------------------------------------------------


def even_odd_parts(p: flint.fmpq_poly) -> tuple:
    """(E(-x), O(-x)) with P(s) = E(s^2) + s O(s^2), so P(j w) = E(-x) + j w O(-x), x = w^2."""
    c = p.coeffs()
    even = [c[k] * (-1) ** (k // 2) for k in range(0, len(c), 2)]
    odd = [c[k] * (-1) ** (k // 2) for k in range(1, len(c), 2)]
    return flint.fmpq_poly(even), flint.fmpq_poly(odd)


X = flint.fmpq_poly([0, 1])


def real_part_numerator(num: Poly, den: Poly) -> flint.fmpq_poly:
    """p(x) = Re[N(j w) D(-j w)] as an exact polynomial in x = w^2.

    Re G(j w) = p(w^2) / |D(j w)|^2, the polynomial whose sign decides SPR.
    """
    ne, no = even_odd_parts(to_fmpq(num))
    de, do = even_odd_parts(to_fmpq(den))
    return ne * de + X * no * do


def imag_part_numerator(num: Poly, den: Poly) -> flint.fmpq_poly:
    """h(x) with Im[N(j w) D(-j w)] = w h(w^2)."""
    ne, no = even_odd_parts(to_fmpq(num))
    de, do = even_odd_parts(to_fmpq(den))
    return no * de - ne * do


def magnitude_squared(poly: Poly) -> flint.fmpq_poly:
    """|P(j w)|^2 as an exact polynomial in x = w^2."""
    e, o = even_odd_parts(to_fmpq(poly))
    return e * e + X * o * o


def evaluate(p: flint.fmpq_poly, x: float) -> float:
    """Value of an exact polynomial at a float point (evaluated exactly, then rounded; ±inf beyond the float
    range, with the exact sign)."""
    q = p(flint.fmpq(*Fraction(x).as_integer_ratio()))
    try:
        return int(q.p) / int(q.q)  # correctly rounded for integers of any size
    except OverflowError:
        return math.inf if int(q.p) > 0 else -math.inf


@dataclass(frozen=True, kw_only=True, repr=False)
class HalflineRoot(Brief):
    """A real root x0 >= 0 of a polynomial in x = w^2 (w0 = sqrt(x0))."""

    x: float
    multiplicity: int
    exact_zero: bool  # x0 == 0 exactly

    _key_numbers = ("x", "omega", "multiplicity")

    @property
    def omega(self) -> float:
        return math.sqrt(max(self.x, 0.0))


def halfline_roots(p: flint.fmpq_poly) -> list:
    """All real roots of ``p`` in [0, inf), rigorously, with multiplicities, ascending.

    The root at 0 is decided exactly (power of x dividing p); the others come
    from flint's certified isolation, whose real roots have an exactly zero
    imaginary part; precision is raised until each isolating ball lies on one side of 0.
    """
    if p.is_zero():
        raise InputError("the zero polynomial has every x as a root", "p")
    out = []
    k = 0
    coeffs = p.coeffs()
    while coeffs[k] == 0:
        k += 1
    if k:
        out.append(HalflineRoot(x=0.0, multiplicity=k, exact_zero=True))
    rest = integer_poly(flint.fmpq_poly(coeffs[k:]))
    if rest.degree() < 1:
        return out
    prec = 53
    while True:
        with flint.ctx.workprec(prec):
            found = [(z, m) for z, m in rest.complex_roots() if z.imag == 0]
            ambiguous = any(not (z.real > 0) and not (z.real < 0) for z, _ in found)
            if not ambiguous:
                out.extend(HalflineRoot(x=float(z.real), multiplicity=m, exact_zero=False)
                           for z, m in found if z.real > 0)
                return sorted(out, key=lambda r: r.x)
        prec *= 2


def leading(p: flint.fmpq_poly) -> Fraction:
    c = p.coeffs()
    return Fraction(int(c[-1].p), int(c[-1].q)) if c else Fraction(0)


def positive_on_halfline(p: flint.fmpq_poly) -> bool:
    """Exact: p(x) > 0 for every x in [0, inf)."""
    return not p.is_zero() and leading(p) > 0 and not halfline_roots(p)


def nonnegative_on_halfline(p: flint.fmpq_poly) -> bool:
    """Exact: p(x) >= 0 for every x in [0, inf) (no sign change at a root in (0, inf))."""
    if p.is_zero():
        return True
    return leading(p) > 0 and all(r.multiplicity % 2 == 0 for r in halfline_roots(p)
                                  if not r.exact_zero)


@dataclass(frozen=True, kw_only=True, repr=False)
class HalflineMinimum(Brief):
    """inf over x in [0, inf] of A(x)/B(x), with the point where it is attained."""

    value: float
    x: float  # math.inf when attained only in the limit
    candidates: int

    _key_numbers = ("value", "x", "candidates")


def ratio_minimum(a: flint.fmpq_poly, b: flint.fmpq_poly) -> HalflineMinimum:
    """Minimum of A(x)/B(x) over [0, inf] (B >= 0 on [0, inf) assumed by the caller).

    Candidates are x = 0, the limit x -> inf and the rigorously isolated real
    roots in (0, inf) of A'B - AB' (the ratio is smooth there); the minimum is
    attained at one of them, so no grid is involved.  Values are computed
    exactly at the (float) root midpoints and rounded.
    """
    if not a.is_zero():  # common factors cancelled: at a zero of B the ratio is +-inf
        g = a.gcd(b)
        a, b = a / g, b / g
    slope = a.derivative() * b - a * b.derivative()
    pts = [0.0]
    if not slope.is_zero():
        pts += [r.x for r in halfline_roots(slope) if not r.exact_zero]
    values = []
    for x in pts:
        ax, bx = evaluate(a, x), evaluate(b, x)
        if bx != 0:
            values.append((ax / bx, x))
        else:
            values.append((math.copysign(math.inf, ax) if ax != 0 else 0.0, x))
    da, db = a.degree(), b.degree()
    if da < db:
        lim = 0.0
    elif da == db:
        lim = float(leading(a) / leading(b))
    else:
        lim = math.copysign(math.inf, float(leading(a) * leading(b)))
    values.append((lim, math.inf))
    best = min(values)
    return HalflineMinimum(value=best[0], x=best[1], candidates=len(values))


# ----------------------------------------------------------------------------------------
# Hurwitz test
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class HurwitzResult(Verdict):
    """Routh-Hurwitz verdict on a polynomial, decided in exact rationals (``method`` "exact").

    ``holds``: every root in the open left half-plane.
    ``routh_column`` is the first column of the Routh array (exact, as far as it
    was built); ``witness_root`` the root with the largest real part (rigorous
    enclosure midpoint) when the polynomial is not Hurwitz (``witness``: ``{"root": z}``).
    """

    holds: bool
    reason: str
    polynomial: Poly
    routh_column: tuple
    rhp_roots: int  # roots with Re >= 0 (counted with multiplicity)
    witness_root: Optional[complex]
    max_real_part: Optional[float]

    _key_numbers = ("rhp_roots", "max_real_part")

    @property
    def method(self) -> str:
        return "exact"

    @property
    def witness(self) -> Optional[dict]:
        return None if self.witness_root is None else {"root": self.witness_root}

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("polynomial", "routh_column"))
        d["polynomial"] = [float(c) for c in self.polynomial]
        d["routh_column"] = [float(c) for c in self.routh_column]
        return d | self.protocol_dict()


def routh_column(poly: Poly) -> tuple:
    """First column of the Routh array in exact rationals; stops at the first zero."""
    a = list(poly) if poly[0] > 0 else [-c for c in poly]
    rows = [a[0::2], a[1::2]]
    col = [rows[0][0]]
    n = degree(poly)
    for _ in range(n):
        prev, cur = rows[-2], rows[-1]
        if not cur or cur[0] == 0:
            col.append(Fraction(0))
            break
        col.append(cur[0])
        nxt = [(cur[0] * (prev[i + 1] if i + 1 < len(prev) else 0)
                - prev[0] * (cur[i + 1] if i + 1 < len(cur) else 0)) / cur[0]
               for i in range(max(len(prev) - 1, 0))]
        rows.append(nxt)
    return tuple(col[:n + 1])


def hurwitz_test(poly, name: str = "polynomial") -> HurwitzResult:
    """Is every root of ``poly`` in the open left half-plane?  Exact Routh-Hurwitz.

    Strict Hurwitz stability holds iff all n + 1 entries of the first column of
    the Routh array are non-zero and of one sign; a zero entry means a root on
    the imaginary axis or in the RHP.  When it fails, the root with the largest
    real part is reported from flint's rigorous root isolation.
    """
    poly = as_poly(poly, name)
    n = degree(poly)
    if n == 0:
        return HurwitzResult(holds=True, reason="constant polynomial: no roots", polynomial=poly,
                             routh_column=(poly[0],), rhp_roots=0, witness_root=None,
                             max_real_part=None)
    col = routh_column(poly)
    ok = len(col) == n + 1 and all(c > 0 for c in col)
    rts = roots_float(poly)
    worst = rts[np.argmax(rts.real)]
    rhp = sum(1 for z, m in roots(poly) for _ in range(m) if not (z.real < 0))
    if ok:
        return HurwitzResult(holds=True, reason=f"Hurwitz: Routh column all positive; max Re(root) = "
                             f"{worst.real:.6g}", polynomial=poly, routh_column=col, rhp_roots=0,
                             witness_root=None, max_real_part=float(worst.real))
    return HurwitzResult(holds=False, reason=f"not Hurwitz: root {_format.root(worst)} has Re >= 0 "
                         f"({rhp} root(s) in the closed right half-plane)",
                         polynomial=poly, routh_column=col, rhp_roots=rhp, witness_root=complex(worst),
                         max_real_part=float(worst.real))
