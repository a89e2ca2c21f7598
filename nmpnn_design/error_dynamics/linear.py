"""Polynomials, rational transfer functions and the error dynamics of Section 4.2.

Everything that is *decided* here is decided in exact rational arithmetic
(python-flint ``fmpq_poly``) or by rigorous root isolation (flint's certified
``complex_roots``, whose real roots carry an exactly zero imaginary part); a
frequency or time grid is never used to decide anything.

Coefficients are read exactly: ints and :class:`fractions.Fraction` as they are,
floats as the shortest decimal that round-trips (``0.1`` is read as 1/10, the
number the user typed), so the paper's printed design is analysed exactly as
printed.  Polynomials are given highest power first, as in MATLAB/python-control.

Contents
--------
* :class:`RationalTF` -- exact SISO transfer function N/D (``to_control()``).
* :func:`statespace_tf` -- the exact TF of a realization (a python-control ``StateSpace``
  included), by exact characteristic polynomials; :func:`as_rational` uses it.
* :func:`hurwitz_test` -- Routh-Hurwitz in exact rationals, failing root reported.
* :func:`error_dynamics` -- G(s) of eq. (27), rho of eq. (28), degree rule (29),
  Gbar = G T of eq. (31) with p = 2 deg(D_L) + r, the realization (32), and the
  checks of Section 4.2 and eq. (49) (G_ad(0) != 0, G_inf, the T^{-1} conditions).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Optional

import flint
import numpy as np

from ..core import format as _format
from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.validate import check_degree, relative_degree
from ..core.verdict import Brief, Verdict
from ..proofs.exact import fmpq_matrix, fmpq_of, fraction_of_decimal, fraction_of_float, fraction_of_fmpq

__all__ = ["exact_number", "as_poly", "to_fmpq", "from_fmpq", "degree", "poly_floats", "poly_str",
           "integer_poly", "roots", "roots_float", "even_odd_parts", "X", "real_part_numerator",
           "imag_part_numerator", "magnitude_squared", "evaluate", "HalflineRoot", "halfline_roots",
           "leading", "positive_on_halfline", "nonnegative_on_halfline", "HalflineMinimum",
           "ratio_minimum", "RationalTF", "is_statespace", "statespace_tf", "as_rational",
           "as_polynomial_tf", "HurwitzResult",
           "routh_column", "hurwitz_test", "FilterCheck", "check_filter", "Realization",
           "companion_realization", "ErrorDynamics", "error_dynamics", "error_dynamics_from_spec"]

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
# rational transfer functions
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, repr=False)
class RationalTF(Brief):
    """Exact SISO transfer function N(s)/D(s) (coefficients highest power first).

    A value type like :class:`~nmpnn_design.core.sets.Box`: ``RationalTF(num, den)``.
    """

    num: Poly
    den: Poly

    _key_numbers = ("order", "relative_degree")

    def _headline(self) -> str:
        return str(self)

    @property
    def order(self) -> int:
        return degree(self.den)

    @property
    def relative_degree(self) -> int:
        return degree(self.den) - degree(self.num) if self.num else math.inf

    @property
    def is_proper(self) -> bool:
        return not self.num or degree(self.num) <= degree(self.den)

    def common_factor(self) -> Poly:
        """Monic gcd of N and D (``(1,)`` when coprime)."""
        if not self.num:
            return (Fraction(1),)
        g = to_fmpq(self.num).gcd(to_fmpq(self.den))
        return from_fmpq(g / fmpq_of(leading(g)))

    def reduced(self) -> "RationalTF":
        """Common factors cancelled exactly; the denominator made monic."""
        if not self.num:
            return RationalTF((), (Fraction(1),))
        g = to_fmpq(self.common_factor())
        n, d = to_fmpq(self.num) / g, to_fmpq(self.den) / g
        lc = fmpq_of(leading(d))
        return RationalTF(from_fmpq(n / lc), from_fmpq(d / lc))

    def __call__(self, s):
        s = np.asarray(s, dtype=complex)
        return np.polyval(poly_floats(self.num) if self.num else [0.0], s) / \
            np.polyval(poly_floats(self.den), s)

    def to_control(self):
        """python-control ``TransferFunction``."""
        import control

        return control.tf(poly_floats(self.num) if self.num else [0.0], poly_floats(self.den))

    def __str__(self) -> str:
        return f"({poly_str(self.num)}) / ({poly_str(self.den)})"

    def to_dict(self) -> dict:
        return {"num": [float(c) for c in self.num], "den": [float(c) for c in self.den],
                "num_exact": [str(c) for c in self.num], "den_exact": [str(c) for c in self.den],
                "text": str(self)}


# ----------------------------------------------------------------------------------------
# state-space models, read exactly
# ----------------------------------------------------------------------------------------


def is_statespace(value) -> bool:
    """A python-control ``StateSpace`` (duck-typed: attributes A, B, C, D)."""
    return all(hasattr(value, k) for k in ("A", "B", "C", "D"))


def _unpack_statespace(A, b, c, d) -> tuple:
    """(A, b, c, d) from a python-control SISO ``StateSpace`` given as A (else unchanged)."""
    if b is None and c is None and is_statespace(A):
        if getattr(A, "dt", 0) not in (0, None):
            raise InputError("only continuous-time systems are supported", "A")
        if A.B.shape[1] != 1 or A.C.shape[0] != 1:
            raise InputError("only SISO systems are supported", "A")
        A, b, c, d = A.A, A.B, A.C, A.D[0, 0]
    return A, b, c, d


def _exact_real(v, name: str) -> Fraction:
    """A real number exactly (a float is its binary value); InputError naming ``name``."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Real, Fraction)):
        raise InputError(f"entry {v!r} is not a real number", name)
    if isinstance(v, numbers.Integral):
        return Fraction(int(v))
    if isinstance(v, Fraction):
        return v
    if not math.isfinite(float(v)):
        raise InputError(f"entry {v!r} is not finite", name)
    return fraction_of_float(v)


def _ss_exact(A, b, c, d) -> tuple:
    """(Aq, bq, cq, d) exact: floats read exactly (their binary value), ints and Fractions
    as they are; b, c as n x 1 columns.  Accepts a python-control SISO ``StateSpace`` as A."""
    A, b, c, d = _unpack_statespace(A, b, c, d)
    exact = _exact_real
    Am = np.asarray(A, dtype=object)
    if Am.ndim != 2 or Am.shape[0] != Am.shape[1] or Am.shape[0] == 0:
        raise InputError(f"must be a non-empty square matrix, got shape {Am.shape}", "A")
    check_degree(Am.shape[0], "A")
    n = Am.shape[0]
    vecs = []
    for name, v in (("b", b), ("c", c)):
        arr = np.asarray(v, dtype=object).ravel() if v is not None else np.array([])
        if arr.size != n:
            raise InputError(f"must have {n} entries (A is {n} x {n}), got {arr.size}", name)
        vecs.append(fmpq_matrix([[exact(x, name)] for x in arr.tolist()]))
    Aq = fmpq_matrix([[exact(x, "A") for x in row] for row in Am.tolist()])
    return Aq, vecs[0], vecs[1], exact(np.asarray(d, dtype=object).ravel()[0] if np.ndim(d)
                                       else d, "d")


def _ss_transfer_function(Aq, bq, cq, d: Fraction) -> RationalTF:
    """The exact TF of the realization: D = det(sI - A), N = det(sI - A + b cᵀ) - D + d D
    (matrix determinant lemma)."""
    den = Aq.charpoly()
    num = (Aq - bq * cq.transpose()).charpoly() - den + fmpq_of(d) * den
    return RationalTF(from_fmpq(num), from_fmpq(den))


def statespace_tf(A, b=None, c=None, d=0) -> RationalTF:
    """The exact transfer function cᵀ(sI - A)⁻¹b + d of a SISO realization.

    The entries are read exactly (a float is the binary number it is, not its decimal
    rounding) and N, D are computed by exact characteristic polynomials
    (:func:`_ss_transfer_function`), never through float ``ss2tf``; D = det(sI - A), so
    uncontrollable or unobservable modes stay as common factors of N/D.

    Parameters
    ----------
    A : (n, n) array, or a python-control SISO ``StateSpace`` (then b, c, d omitted)
    b, c : length-n arrays
    d : number
    """
    return _ss_transfer_function(*_ss_exact(A, b, c, d))


def as_rational(num, den=None, name: str = "G", require_proper: bool = True) -> RationalTF:
    """A :class:`RationalTF` from ``(num, den)`` lists, a ``(num, den)`` pair, a
    python-control SISO ``TransferFunction`` or ``StateSpace``, or a :class:`RationalTF`.

    A ``StateSpace`` is converted exactly on its realization (:func:`statespace_tf`:
    floats taken as the binary numbers they are, exact characteristic polynomials), so
    its hidden modes appear as common factors.

    Raises :class:`InputError` for a zero denominator, MIMO or discrete-time
    systems, and (``require_proper``) an improper transfer function.
    """
    if den is None:
        if isinstance(num, RationalTF):
            tf = num
        elif is_statespace(num):
            try:
                tf = statespace_tf(num)
            except InputError as exc:
                raise InputError(str(exc), name) from None
        elif hasattr(num, "num") and hasattr(num, "den") and hasattr(num, "dt"):
            if num.dt not in (0, None):
                raise InputError("only continuous-time transfer functions are supported", name)
            if getattr(num, "ninputs", 1) != 1 or getattr(num, "noutputs", 1) != 1:
                raise InputError("only SISO transfer functions are supported", name)
            tf = RationalTF(as_poly(np.ravel(num.num[0][0]), f"{name}.num", allow_zero=True),
                            as_poly(np.ravel(num.den[0][0]), f"{name}.den"))
        elif isinstance(num, (tuple, list)) and len(num) == 2 and all(
                hasattr(v, "__iter__") and not isinstance(v, str) for v in num):
            tf = RationalTF(as_poly(num[0], f"{name}.num", allow_zero=True),
                            as_poly(num[1], f"{name}.den"))
        else:
            raise InputError("give num and den coefficient lists, a (num, den) pair or a "
                             "python-control TransferFunction or StateSpace", name)
    else:
        tf = RationalTF(as_poly(num, f"{name}.num", allow_zero=True), as_poly(den, f"{name}.den"))
    if require_proper and not tf.is_proper:
        raise InputError(f"improper transfer function: deg N = {degree(tf.num)} > "
                         f"deg D = {degree(tf.den)}", name)
    return tf


def as_polynomial_tf(value, name: str) -> Poly:
    """A polynomial from a coefficient list or a TransferFunction (or static StateSpace)
    with constant denominator."""
    if is_statespace(value) or (hasattr(value, "num") and hasattr(value, "den")
                                and hasattr(value, "dt")):
        tf = as_rational(value, name=name, require_proper=False)
        if degree(tf.den) != 0:
            raise InputError("must be a polynomial (constant denominator); T(s) is the "
                             "polynomial whose inverse is the low-pass filter T^{-1}(s)", name)
        return tuple(c / tf.den[0] for c in tf.num)
    return as_poly(value, name)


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


# ----------------------------------------------------------------------------------------
# T^{-1}(s) conditions (Section 4.2, Lemma 2)
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class FilterCheck(Verdict):
    """The two conditions of Section 4.2 on the low-pass filter T^{-1}(s).

    ``hinf_holds``: ||T^{-1}||_inf <= 1, decided exactly as
    |T(j w)|^2 - 1 >= 0 on x = w^2 in [0, inf); ``hinf_norm`` its value and
    ``hinf_omega`` where it is attained.
    ``overshoot_holds``: the step response of T^{-1} has no overshoot (True /
    False / None = undecided; ``no_overshoot`` spells it ``"holds"``, ``"fails"``
    or ``"undecided"``); ``overshoot_reason`` says how it was decided.
    Decided exactly: T not Hurwitz (fails), deg T <= 1 or all roots real and
    negative (holds: the impulse response is a convolution of positive
    exponentials, so the step response is monotone), deg T = 2 with complex
    roots (fails, overshoot exp(-pi zeta / sqrt(1 - zeta^2))).  Otherwise an
    overshoot is searched for with ball arithmetic (rigorous ``fails`` witness,
    ``method`` "proved"); when none is found the verdict is undecided.

    ``holds`` is both conditions (False if either fails, None if the overshoot is
    undecided and the H-infinity bound holds).
    """

    T: Poly
    hurwitz: bool
    hinf_norm: float
    hinf_omega: float
    hinf_holds: bool
    overshoot_holds: Optional[bool]
    overshoot: Optional[float]
    overshoot_time: Optional[float]
    overshoot_reason: str
    real_negative_roots: bool
    method: str

    _key_numbers = ("hinf_norm", "overshoot", "overshoot_time")

    @property
    def no_overshoot(self) -> str:
        """``"holds"``, ``"fails"`` or ``"undecided"`` (from ``overshoot_holds``)."""
        return {True: "holds", False: "fails", None: "undecided"}[self.overshoot_holds]

    @property
    def holds(self) -> Optional[bool]:
        if not self.hinf_holds or self.overshoot_holds is False:
            return False
        return self.overshoot_holds

    @property
    def reason(self) -> str:
        return (f"||T^-1||_inf = {self.hinf_norm:.6g} ({'<=' if self.hinf_holds else '>'} 1); "
                f"step response without overshoot {self.no_overshoot}: {self.overshoot_reason}")

    @property
    def witness(self) -> Optional[dict]:
        if self.overshoot_holds is False and self.overshoot_time is not None:
            return {"t": self.overshoot_time, "overshoot": self.overshoot}
        if not self.hinf_holds:
            return {"omega": self.hinf_omega, "hinf_norm": self.hinf_norm}
        return None

    def _headline(self) -> str:
        return (f"||T^-1||_inf {'<=' if self.hinf_holds else '>'} 1, "
                f"no overshoot {self.no_overshoot}")

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("T",))
        d["T"] = [float(c) for c in self.T]
        d["no_overshoot"] = self.no_overshoot
        return d | self.protocol_dict()


def check_filter(T, name: str = "T") -> FilterCheck:
    """Decide ||T^{-1}||_inf <= 1 and 'step response of T^{-1} without overshoot'.

    Parameters
    ----------
    T : coefficient list (highest power first) or TransferFunction with constant denominator
        The polynomial T(s) of eqs. (29)-(31); T^{-1}(s) = 1/T(s) is the low-pass filter.
    """
    T = as_polynomial_tf(T, name)
    if T[-1] == 0:
        raise InputError("T(0) = 0: T^{-1}(s) = 1/T(s) has a pole at s = 0", name)
    hz = hurwitz_test(T, name)
    mag = magnitude_squared(T)
    ext = ratio_minimum(mag, flint.fmpq_poly([1]))
    hinf = math.inf if ext.value <= 0 else 1.0 / math.sqrt(ext.value)
    hinf_omega = math.sqrt(ext.x) if math.isfinite(ext.x) else math.inf
    hinf_holds = hz.holds and nonnegative_on_halfline(mag - 1)
    rts = roots(T)
    real_neg = all(z.imag == 0 and z.real < 0 for z, _ in rts)
    n = degree(T)
    overshoot, t_os = None, None
    method = "exact"
    if not hz.holds:
        verdict, why = "fails", f"T^(-1) is unstable: {hz.reason}"
    elif T[-1] < 0:  # Hurwitz: all coefficients share the sign of T(0)
        verdict = "fails"
        why = (f"T(0) = {float(T[-1]):.6g} < 0: T^(-1) flips the sign of positive signals "
               "(Lemma 2 needs T^(-1) g > 0 for g > 0)")
    elif n <= 1 or real_neg:
        verdict = "holds"
        why = ("all roots of T are real and negative (certified): the impulse response of "
               "T^(-1) is a convolution of positive exponentials, so the step response is "
               "monotone" if n > 1 else "first-order lag: monotone step response")
    elif n == 2:
        a2, a1, a0 = (float(c) for c in T)
        wn = math.sqrt(a0 / a2)
        zeta = a1 / (2 * a2 * wn)
        overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))
        t_os = math.pi / (wn * math.sqrt(1 - zeta * zeta))
        verdict = "fails"
        why = (f"second order with complex roots (zeta = {zeta:.6g} < 1): overshoot "
               f"{100 * overshoot:.4g} % at t = {t_os:.6g}")
    else:
        found = _rigorous_overshoot(T)
        method = "proved"
        if found is None:
            verdict = "undecided"
            why = ("T has complex roots and order > 2: no overshoot found by a rigorous "
                   "ball-arithmetic search, but its absence is not proved (outside the class "
                   "decided exactly: real negative roots, or order <= 2)")
        else:
            t_os, overshoot = found
            verdict = "fails"
            why = (f"overshoot proved by ball arithmetic: step response exceeds its final "
                   f"value by {100 * overshoot:.4g} % at t = {t_os:.6g}")
    return FilterCheck(T=T, hurwitz=hz.holds, hinf_norm=hinf, hinf_omega=hinf_omega,
                       hinf_holds=hinf_holds,
                       overshoot_holds={"holds": True, "fails": False, "undecided": None}[verdict],
                       overshoot=overshoot, overshoot_time=t_os, overshoot_reason=why,
                       real_negative_roots=real_neg, method=method)


def _rigorous_overshoot(T: Poly, samples: int = 400) -> Optional[tuple]:
    """Search t for step(t) > step(inf) of 1/T(s), each candidate proved with arb_mat.exp."""
    import scipy.signal

    tf = scipy.signal.lti([1.0], poly_floats(T))
    slowest = min(abs(z.real) for z in roots_float(T))
    t = np.linspace(0, 12.0 / slowest, samples)
    _, y = scipy.signal.step(tf, T=t)
    final = 1.0 / float(T[-1])
    k = int(np.argmax(y))
    if y[k] <= final * (1 + 1e-9):
        return None
    n = degree(T)
    lc = T[0]
    a = [c / lc for c in T[1:]]
    # companion realization of 1/T: x' = A x + b u, y = x_1 / lc, augmented with the input
    M = [[flint.arb(0)] * (n + 1) for _ in range(n + 1)]
    for i in range(n - 1):
        M[i][i + 1] = flint.arb(1)
    for j in range(n):
        M[n - 1][j] = -flint.arb(fmpq_of(a[n - 1 - j]))
    M[n - 1][n] = flint.arb(1)
    tk = flint.arb(fmpq_of(Fraction(float(t[k]))))
    E = (flint.arb_mat(M) * tk).exp()
    yk = E[0, n] / flint.arb(fmpq_of(lc))
    excess = yk - flint.arb(fmpq_of(1 / T[-1]))
    if excess > 0:
        return float(t[k]), float(excess) / final
    return None


# ----------------------------------------------------------------------------------------
# error dynamics, Section 4.2
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True, repr=False)
class Realization(Brief):
    """State-space realization (A, b, c) of a strictly proper TF, eq. (32).

    Controllable canonical form of the *reduced* transfer function, exact
    (``A_exact`` ... as Fractions) and as float arrays; Gbar(s) = c^T (sI - A)^{-1} b.
    """

    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    A_exact: tuple = field(repr=False)
    b_exact: tuple = field(repr=False)
    c_exact: tuple = field(repr=False)

    _key_numbers = ("order",)

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    def _headline(self) -> str:
        return "controllable canonical form (A, b, c), eq. (32)"

    def to_control(self):
        """python-control ``StateSpace`` (A, b, cᵀ, 0) of the float entries."""
        import control

        return control.ss(self.A, self.b[:, None], self.c[None, :], [[0.0]])

    def to_dict(self) -> dict:
        return dataclass_to_dict(self, exclude=("A_exact", "b_exact", "c_exact"))


def companion_realization(tf: RationalTF) -> Realization:
    """Controllable canonical form of a strictly proper TF (exact), D = 0."""
    red = tf.reduced()
    if not red.num or degree(red.num) >= degree(red.den):
        raise InputError("a realization with D = 0 needs a strictly proper transfer function",
                         "G")
    n = degree(red.den)
    a = red.den[1:]  # monic
    num = (Fraction(0),) * (n - len(red.num)) + red.num  # length n, highest power s^{n-1}
    A = [[Fraction(0)] * n for _ in range(n)]
    for i in range(n - 1):
        A[i][i + 1] = Fraction(1)
    for j in range(n):
        A[n - 1][j] = -a[n - 1 - j]
    b = tuple(Fraction(0) for _ in range(n - 1)) + (Fraction(1),)
    c = tuple(reversed(num))  # state x = [w, w', ..., w^{(n-1)}], y = sum c_k w^{(k)}
    A = tuple(tuple(r) for r in A)
    f = np.vectorize(float)
    return Realization(A=f(np.array(A, dtype=object)).astype(float),
                       b=np.array([float(v) for v in b]), c=np.array([float(v) for v in c]),
                       A_exact=A, b_exact=b, c_exact=c)


@dataclass(frozen=True, kw_only=True, repr=False)
class ErrorDynamics(Verdict):
    """G(s), rho, Gbar(s), realization and checks of Section 4.2 (eqs. 24-32, 49).

    The verdict (``holds``, ``method`` "exact") is that every structural check of
    :meth:`checks` holds; ``witness`` names the failing checks.

    Attributes
    ----------
    G : RationalTF
        Eq. (27): D_L N_ad / (D_ad (s^r D_L + N_L)).
    rho : int
        Relative degree of G (eq. 28); ``rho_formula`` is deg(D_L) + r - deg(N_ad).
    degree_rule_holds : bool
        Eq. (29): deg(N_ad) + deg(T) = deg(D_L) + r - 1.
    Gbar : RationalTF
        Eq. (31): G T; ``p`` = 2 deg(D_L) + r as printed, ``order`` its actual order.
    realization : Realization or None
        (A_cl, b_cl, c_cl) of eq. (32) (None when Gbar is not strictly proper).
    closed_loop : HurwitzResult
        s^r D_L + N_L Hurwitz (the failing root when not).
    complete : bool
        All coefficients of s^r D_L + N_L non-zero (the paper's necessary condition).
    gad_dc : float
        G_ad(0); ``gad_dc_nonzero`` the check G_ad(0) != 0 (exact).
    G_inf : float
        inf_w |G_ad(j w)| (eq. 49), attained at ``G_inf_omega`` (inf if only in the limit).
    filter : FilterCheck
        The T^{-1} conditions.
    """

    r: int
    N_L: Poly
    D_L: Poly
    N_ad: Poly
    D_ad: Poly
    T: Poly
    closed_loop_poly: Poly
    closed_loop: HurwitzResult
    complete: bool
    deg_nad_le_deg_dl: bool
    deg_dad_eq_deg_dl: bool
    G: RationalTF
    rho: int
    rho_formula: int
    degree_rule_holds: bool
    Gbar: RationalTF
    p: int
    order: int
    gbar_relative_degree: int
    cancelled: Poly
    realization: Optional[Realization]
    gad_dc: float
    gad_dc_nonzero: bool
    G_inf: float
    G_inf_omega: float
    gad_hurwitz: HurwitzResult
    filter: FilterCheck
    notes: tuple

    _key_numbers = ("rho", "order", "gad_dc", "G_inf")

    @property
    def method(self) -> str:
        return "exact"

    @property
    def holds(self) -> bool:
        return all(self.checks().values())

    @property
    def failed_checks(self) -> tuple:
        return tuple(name for name, ok in self.checks().items() if not ok)

    @property
    def reason(self) -> str:
        if self.holds:
            return "all structural checks of Section 4.2 hold: " + ", ".join(self.checks())
        return "fails: " + ", ".join(self.failed_checks)

    @property
    def witness(self) -> Optional[dict]:
        if self.holds:
            return None
        out = {"failed": list(self.failed_checks)}
        if self.closed_loop.witness_root is not None:
            out["closed_loop_root"] = self.closed_loop.witness_root
        return out

    def _headline(self) -> str:
        return f"Gbar = {self.Gbar}" if self.holds else self.reason

    def checks(self) -> dict:
        """Name -> bool of every check (the verdict table)."""
        return {
            "closed_loop_hurwitz": self.closed_loop.holds,
            "closed_loop_complete": self.complete,
            "deg_N_ad_le_deg_D_L": self.deg_nad_le_deg_dl,
            "deg_D_ad_eq_deg_D_L": self.deg_dad_eq_deg_dl,
            "degree_rule_29": self.degree_rule_holds,
            "D_ad_hurwitz": self.gad_hurwitz.holds,
            "G_ad_0_nonzero": self.gad_dc_nonzero,
            "Tinv_hinf_le_1": self.filter.hinf_holds,
            "Tinv_no_overshoot": self.filter.overshoot_holds is True,
        }

    def to_control(self) -> dict:
        """python-control objects: ``"G"``, ``"Gbar"``, ``"L"`` (N_L/D_L), ``"G_ad"``
        (``TransferFunction``) and ``"realization"`` (``StateSpace`` of eq. (32), None when
        Gbar is not strictly proper)."""
        return {"G": self.G.to_control(), "Gbar": self.Gbar.to_control(),
                "L": RationalTF(self.N_L, self.D_L).to_control(),
                "G_ad": RationalTF(self.N_ad, self.D_ad).to_control(),
                "realization": None if self.realization is None else self.realization.to_control()}

    def summary(self) -> str:
        lines = [f"G(s)    = {self.G}   (rho = {self.rho})",
                 f"Gbar(s) = {self.Gbar}   (order {self.order}, p = {self.p}, "
                 f"relative degree {self.gbar_relative_degree})",
                 f"s^r D_L + N_L = {poly_str(self.closed_loop_poly)}: {self.closed_loop.reason}",
                 f"complete: {self.complete};  deg N_ad <= deg D_L: {self.deg_nad_le_deg_dl};  "
                 f"degree rule (29): {self.degree_rule_holds}",
                 f"G_ad(0) = {self.gad_dc:.6g};  G_inf = inf |G_ad(jw)| = {self.G_inf:.6g} "
                 f"at w = {self.G_inf_omega:.6g}",
                 f"||T^-1||_inf = {self.filter.hinf_norm:.6g} (<= 1: {self.filter.hinf_holds}); "
                 f"no overshoot: {self.filter.no_overshoot} ({self.filter.overshoot_reason})"]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        d = dataclass_to_dict(self, exclude=("N_L", "D_L", "N_ad", "D_ad", "T",
                                             "closed_loop_poly", "cancelled"))
        for key in ("N_L", "D_L", "N_ad", "D_ad", "T", "closed_loop_poly", "cancelled"):
            d[key] = [float(c) for c in getattr(self, key)]
        d["checks"] = self.checks()
        return d | self.protocol_dict()


def error_dynamics(r: int, L, G_ad, T) -> ErrorDynamics:
    """Build the filtered error dynamics of Section 4.2 and check them.

    Parameters
    ----------
    r : int
        Relative degree of the plant (eq. 1), r >= 1.
    L : (N_L, D_L) pair of coefficient lists, or python-control TransferFunction / StateSpace
        Linear compensator u_L = (N_L / D_L) e, eq. (24); must be proper.  A StateSpace is
        converted exactly on its realization (:func:`statespace_tf`).
    G_ad : (N_ad, D_ad) pair, or TransferFunction / StateSpace
        Error filter e~ = (N_ad / D_ad) e, eq. (25); must be proper.
    T : coefficient list or TransferFunction with constant denominator
        The polynomial T(s) of eqs. (29)-(31).

    Returns
    -------
    ErrorDynamics
        G of eq. (27), rho (28), rule (29), Gbar = G T (31), realization (32), checks;
        :meth:`ErrorDynamics.to_control` gives them back as python-control objects.
    """
    r = relative_degree(r, "r")
    Ltf = as_rational(L, name="L")
    Gad = as_rational(G_ad, name="G_ad")
    if not Ltf.num:
        raise InputError("N_L = 0: no linear compensator", "N_L")
    if not Gad.num:
        raise InputError("N_ad = 0: the filtered error e~ would vanish", "N_ad")
    Tp = as_polynomial_tf(T, "T")
    N_L, D_L, N_ad, D_ad = Ltf.num, Ltf.den, Gad.num, Gad.den
    fN_L, fD_L = to_fmpq(N_L), to_fmpq(D_L)
    sr = flint.fmpq_poly([0] * r + [1])
    cl = from_fmpq(sr * fD_L + fN_L)
    cl_h = hurwitz_test(cl, "s^r D_L + N_L")
    complete = all(c != 0 for c in cl)
    G = RationalTF(from_fmpq(fD_L * to_fmpq(N_ad)), from_fmpq(to_fmpq(D_ad) * to_fmpq(cl)))
    Gbar = RationalTF(from_fmpq(to_fmpq(G.num) * to_fmpq(Tp)), G.den)
    red = Gbar.reduced()
    cancelled = RationalTF(Gbar.num, Gbar.den).common_factor()
    notes = []
    if degree(cancelled) > 0:
        notes.append(f"Gbar has the common factor {poly_str(cancelled)} (cancelled; hidden "
                     f"mode(s) {'stable' if hurwitz_test(cancelled).holds else 'UNSTABLE'})")
    realization = None
    if red.num and degree(red.num) < degree(red.den):
        realization = companion_realization(red)
    else:
        notes.append("Gbar is not strictly proper: no realization (32) with D = 0")
    if D_L[-1] == 0:
        notes.append("D_L(0) = 0 (integral action): G(0) = Gbar(0) = 0, so Re Gbar(j0) = 0 and "
                     "Gbar cannot be SPR for any N_ad, T")
    gad_dc = float(N_ad[-1] / D_ad[-1]) if D_ad[-1] != 0 else math.inf
    gad_h = hurwitz_test(D_ad, "D_ad")
    if gad_h.holds:
        ext = ratio_minimum(magnitude_squared(N_ad), magnitude_squared(D_ad))
        g_inf = math.sqrt(max(ext.value, 0.0))
        g_inf_w = math.sqrt(ext.x) if math.isfinite(ext.x) else math.inf
    else:
        g_inf, g_inf_w = math.nan, math.nan
        notes.append("D_ad is not Hurwitz: G_inf undefined")
    return ErrorDynamics(
        r=r, N_L=N_L, D_L=D_L, N_ad=N_ad, D_ad=D_ad, T=Tp, closed_loop_poly=cl,
        closed_loop=cl_h, complete=complete,
        deg_nad_le_deg_dl=degree(N_ad) <= degree(D_L),
        deg_dad_eq_deg_dl=degree(D_ad) == degree(D_L),
        G=G, rho=G.relative_degree, rho_formula=degree(D_L) + r - degree(N_ad),
        degree_rule_holds=degree(N_ad) + degree(Tp) == degree(D_L) + r - 1,
        Gbar=Gbar, p=2 * degree(D_L) + r, order=degree(red.den),
        gbar_relative_degree=Gbar.relative_degree, cancelled=cancelled,
        realization=realization, gad_dc=gad_dc, gad_dc_nonzero=N_ad[-1] != 0,
        G_inf=g_inf, G_inf_omega=g_inf_w, gad_hurwitz=gad_h, filter=check_filter(Tp),
        notes=tuple(notes))


def error_dynamics_from_spec(spec) -> ErrorDynamics:
    """:func:`error_dynamics` on a :class:`~nmpnn_design.model.spec.DesignSpec`.

    Parameters
    ----------
    spec : DesignSpec
        Its ``plant.r`` and its ``[error_dynamics]`` section (L = N_L/D_L, G_ad = N_ad/D_ad, T).
    """
    lin = spec.linear
    return error_dynamics(spec.plant.r, (lin.N_L, lin.D_L), (lin.N_ad, lin.D_ad), lin.T)
