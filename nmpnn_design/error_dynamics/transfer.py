"""Exact SISO transfer functions: :class:`RationalTF` (N/D with exact coefficients, ``to_control()``), the exact
transfer function of a state-space realization (:func:`statespace_tf`, a python-control ``StateSpace`` included,
by exact characteristic polynomials), and :func:`as_rational`, which reads either."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING, Any, Optional, Union

import numpy as np

from ..core.errors import InputError
from ..core.validate import check_degree
from ..core.verdict import Brief
from ..proofs.exact import fmpq_matrix, fmpq_of, fraction_of_float
from .polynomials import Poly, as_poly, degree, from_fmpq, leading, poly_floats, poly_str, to_fmpq

if TYPE_CHECKING:
    from ..core.types import ArrayLike, Matrix

__all__ = ["RationalTF", "is_statespace", "statespace_tf", "as_rational", "as_polynomial_tf"]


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


def statespace_tf(A: Union[Matrix, Any], b: Optional[ArrayLike] = None, c: Optional[ArrayLike] = None,
                  d: float = 0) -> RationalTF:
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
