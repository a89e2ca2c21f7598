"""Rigorous interval evaluation of CasADi SX graphs and a branch-and-bound prover.

Many hypotheses of the paper are inequalities that must hold on a compact set:
Assumption 2 (sign of ∂b/∂u), the contraction condition (22)/(23), the conic
sector bound (2), the ISPS decrease inequality of Theorem 1.  Sampling finds
counterexamples but proves nothing; this module does both.

* :func:`interval_eval` walks an SX :class:`casadi.Function` instruction by
  instruction (``n_instructions``, ``instruction_id``, ``instruction_input``,
  ``instruction_output``, ``instruction_constant``) and evaluates it over many
  boxes at once (numpy, vectorised over boxes), returning an enclosure
  ``[lo, hi]`` guaranteed to contain every real value of every output over each
  box.
* :func:`prove` decides ``f(x) <relation> bound for all x in box`` by
  branch and bound on top of it, and actively searches for counterexamples.
  A proof comes with its bisection tree (:class:`CoverProof`, a compact lossless
  JSON form), which :func:`replay_proof` re-checks without any search or time
  budget: one interval evaluation per leaf of the cover.

Rounding model (why ``np.nextafter`` and not ball arithmetic)
-------------------------------------------------------------
Enclosures are computed in IEEE float64 with round-to-nearest and then
rounded *outward*:

* ``+ - * /`` and ``sqrt`` are correctly rounded by IEEE 754 (error ≤ ½ ulp),
  so moving each bound one ulp outward with ``np.nextafter`` is sound.
  Negation, ``2·x``, ``abs``, ``sign``, ``fmin``/``fmax`` are exact.
* NumPy's elementary functions (``exp log sin cos tan sinh cosh tanh atan``
  and ``power``) are *not* correctly rounded: glibc documents errors of a few
  ulp, and on AVX-512 machines NumPy dispatches to SVML kernels that it
  validates to at most 4 ulp (``numpy/_core/tests/test_umath_accuracy.py``).
  Their results are therefore widened by the relative amount ``2**-46``
  (at least 64 ulp for normal numbers, a 16× safety factor over the 4-ulp
  figure) plus the absolute amount ``2**-1022`` (covers subnormal results),
  followed by one more ``nextafter``.  ``tests/test_interval.py`` measures the
  actual NumPy-vs-arb error on this machine and checks it stays far below
  the bound.
* Where the true range is known, the widened bounds are clipped to it
  (``exp ≥ 0``, ``cosh ≥ 1``, ``|sin|, |cos|, |tanh| ≤ 1``, ``x² ≥ 0``...), so
  e.g. ``x²`` on ``[-1, 2]`` gives ``[0, 4 + 1 ulp]``.

Python-flint ``arb`` balls would give correctly rounded transcendental
functions but cost a Python object per number (≈ 10⁴ box evaluations/s); the
float64 scheme above runs at millions of box evaluations per second.  Ball
arithmetic is used where it matters and is cheap: to *confirm* a
counterexample point at 128+ bits (:func:`point_enclosure`), which also
handles exact cases such as ``1 − exp(0) = 0`` exactly.

Domain of definition
--------------------
A non-finite constant in the graph (what CasADi's constant folding leaves of
``pi/0``) counts as a domain violation too.  ``log``/``sqrt`` of an interval
reaching outside their domain (``log`` needs
``x > 0``, ``sqrt`` ``x ≥ 0``), division by (or inverse of) an interval
containing 0, ``tan`` across a pole, ``x^c`` with non-integer ``c`` on
negative ``x`` and a pole of ``x^c`` with ``c < 0`` are *domain violations*:
internally the result becomes NaN, NaN propagates, and the public outputs
are the infinite enclosure ``[-inf, +inf]`` together with a ``domain`` flag
(:meth:`IntervalProgram.evaluate`).  An indeterminate ``0·∞`` or ``∞ − ∞``
arising from an overflowed bound is treated the same way (conservative).
Nothing is ever silently clipped to the domain.
"""

from __future__ import annotations

import base64
import binascii
import math
import time
import zlib
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import casadi as ca
import numpy as np

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.sets import Box

__all__ = ["PROOF_BOXES", "IntervalProgram", "ProofResult", "CoverProof", "ReplayResult", "interval_eval",
           "point_enclosure", "prove", "replay_proof", "RELATIONS", "LIBM_RELATIVE_WIDENING",
           "PROOF_FORMAT", "MAX_PROOF_NODES"]

#: Relative widening of NumPy elementary-function results (≥ 64 ulp, see module docstring).
LIBM_RELATIVE_WIDENING = 2.0 ** -46
_LIBM_ABSOLUTE_WIDENING = 2.0 ** -1022
_SHRINK = 1.0 - LIBM_RELATIVE_WIDENING
_GROW = 1.0 + LIBM_RELATIVE_WIDENING
_INF = np.inf
_NAN = np.nan
_PI = math.pi
_HALF_PI_UP = float(np.nextafter(math.pi / 2, np.inf))  # > π/2 (float(π/2) < π/2)
# Slack when deciding whether an interval contains a critical point kπ (or π/2 + kπ):
# generous, because including an extremum that is not there only costs tightness.
_LATTICE_SLACK = 1e-9

#: The relations :func:`prove` decides.
RELATIONS = (">", ">=", "<", "<=")

#: Budget of box evaluations of one proof search of a design (:func:`prove`'s ``max_boxes``): a count, not seconds,
#: so that a design decides the same on a slow machine and ``verify`` can re-run the same search (about 0.1-0.3 s
#: per proof here, at roughly a million boxes a second).
PROOF_BOXES = 200_000

#: ``format`` tag of :meth:`CoverProof.to_dict`.
PROOF_FORMAT = "bisection-preorder-v2"
#: Most nodes a stored proof may have (:meth:`CoverProof.from_dict` refuses larger ones before decompressing).
MAX_PROOF_NODES = 1 << 24


# ---------------------------------------------------------------------------
# directed rounding helpers
# ---------------------------------------------------------------------------
def _dn(x):
    """One ulp toward -inf (bounds of correctly rounded operations)."""
    return np.nextafter(x, -_INF)


def _up(x):
    return np.nextafter(x, _INF)


def _tdn(y):
    """Lower bound for a NumPy elementary-function result ``y`` (see module docstring)."""
    return np.nextafter(np.minimum(y * _SHRINK, y * _GROW) - _LIBM_ABSOLUTE_WIDENING, -_INF)


def _tup(y):
    return np.nextafter(np.maximum(y * _SHRINK, y * _GROW) + _LIBM_ABSOLUTE_WIDENING, _INF)


def _nan_where(mask, lo, hi):
    """Mark a domain violation: both bounds NaN where ``mask``."""
    return np.where(mask, _NAN, lo), np.where(mask, _NAN, hi)


def _lattice_hits(lo, hi, offset):
    """Does ``[lo, hi]`` (possibly) contain ``(k + offset)·π`` for an even / odd integer k?

    Conservative: the scaled interval is widened, so a critical point is never
    missed (reporting one that is not there only loses tightness).
    """
    t_lo = lo / _PI - offset
    t_hi = hi / _PI - offset
    t_lo = t_lo - _LATTICE_SLACK * (1.0 + np.abs(t_lo))
    t_hi = t_hi + _LATTICE_SLACK * (1.0 + np.abs(t_hi))
    k_lo = np.ceil(t_lo)
    k_hi = np.floor(t_hi)
    some = k_lo <= k_hi
    several = k_hi - k_lo >= 1.0
    lo_even = np.fmod(k_lo, 2.0) == 0.0
    has_even = some & (several | lo_even)
    has_odd = some & (several | ~lo_even)
    return has_even, has_odd


# ---------------------------------------------------------------------------
# interval rules: each takes and returns bound arrays; NaN propagates
# ---------------------------------------------------------------------------
def _sum_dn(a, b):
    """Lower bound of the exact a + b: the rounded sum, moved down only when the
    error-free transformation TwoSum (Knuth) shows it rounded up.  Keeps exact sums
    exact (1 − 1 = 0), so that non-strict relations can be proved at equality."""
    s = a + b
    bb = s - a
    err = (a - (s - bb)) + (b - bb)
    return np.where(err < 0.0, _dn(s), s)


def _sum_up(a, b):
    s = a + b
    bb = s - a
    err = (a - (s - bb)) + (b - bb)
    return np.where(err > 0.0, _up(s), s)


def _add(a, b, c, d):
    return _sum_dn(a, c), _sum_up(b, d)


def _sub(a, b, c, d):
    return _sum_dn(a, -d), _sum_up(b, -c)


def _mul(a, b, c, d):
    p1, p2, p3, p4 = a * c, a * d, b * c, b * d
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    return _dn(lo), _up(hi)


def _mul_const(k: float):
    """Multiplication by the exact constant ``k`` (two products instead of four)."""
    def rule(a, b):
        p, q = a * k, b * k
        if k >= 0.0:
            return _dn(p), _up(q)
        return _dn(q), _up(p)
    return rule


def _div(a, b, c, d):
    q1, q2, q3, q4 = a / c, a / d, b / c, b / d
    lo = np.minimum(np.minimum(q1, q2), np.minimum(q3, q4))
    hi = np.maximum(np.maximum(q1, q2), np.maximum(q3, q4))
    return _nan_where((c <= 0.0) & (d >= 0.0), _dn(lo), _up(hi))


def _inv(a, b):
    return _nan_where((a <= 0.0) & (b >= 0.0), _dn(1.0 / b), _up(1.0 / a))


def _neg(a, b):
    return -b, -a


def _twice(a, b):
    return 2.0 * a, 2.0 * b


def _assign(a, b):
    return a, b


def _sq(a, b):
    a2, b2 = a * a, b * b
    lo = np.where(a > 0.0, a2, np.where(b < 0.0, b2, 0.0))
    return np.maximum(_dn(lo), 0.0), _up(np.maximum(a2, b2))


def _fabs(a, b):
    lo = np.where(a >= 0.0, a, np.where(b <= 0.0, -b, 0.0))
    return lo, np.maximum(-a, b)


def _sign(a, b):
    return np.sign(a), np.sign(b)


def _fmin(a, b, c, d):
    return np.minimum(a, c), np.minimum(b, d)


def _fmax(a, b, c, d):
    return np.maximum(a, c), np.maximum(b, d)


def _sqrt(a, b):
    lo, hi = np.maximum(_dn(np.sqrt(a)), 0.0), _up(np.sqrt(b))
    return _nan_where(a < 0.0, lo, hi)


def _increasing(fn: Callable, floor: float = -_INF, ceil: float = _INF):
    """Rule for a monotone increasing elementary function with range in [floor, ceil]."""
    def rule(a, b):
        return np.clip(_tdn(fn(a)), floor, ceil), np.clip(_tup(fn(b)), floor, ceil)
    return rule


def _log(a, b):
    return _nan_where(a <= 0.0, _tdn(np.log(a)), _tup(np.log(b)))


def _cosh(a, b):
    ca_, cb = np.cosh(a), np.cosh(b)
    lo = np.where(a > 0.0, ca_, np.where(b < 0.0, cb, 1.0))
    return np.maximum(_tdn(lo), 1.0), _tup(np.maximum(ca_, cb))


def _trig(fn: Callable, offset: float):
    """sin (offset ½) or cos (offset 0): maxima at (2k + offset)π, minima at (2k + 1 + offset)π."""
    def rule(a, b):
        fa, fb = fn(a), fn(b)
        has_max, has_min = _lattice_hits(a, b, offset)
        lo = np.where(has_min, -1.0, np.maximum(_tdn(np.minimum(fa, fb)), -1.0))
        hi = np.where(has_max, 1.0, np.minimum(_tup(np.maximum(fa, fb)), 1.0))
        return lo, hi
    return rule


def _tan(a, b):
    has_even, has_odd = _lattice_hits(a, b, 0.5)
    return _nan_where(has_even | has_odd, _tdn(np.tan(a)), _tup(np.tan(b)))


def _constpow(c: float):
    """Rule for ``x**c`` with a constant exponent ``c`` (C ``pow`` semantics)."""
    is_int = float(c).is_integer() and abs(c) < 2.0 ** 53
    even = is_int and (int(c) % 2 == 0)

    def rule(a, b):
        if c == 0.0:
            one = np.ones(np.broadcast(a, b).shape)
            return _nan_where(np.isnan(a) | np.isnan(b), one, one)
        pa, pb = np.power(a, c), np.power(b, c)
        lo, hi = _tdn(np.minimum(pa, pb)), _tup(np.maximum(pa, pb))
        straddles = (a < 0.0) & (b > 0.0)
        if even and c > 0:
            lo = np.where(straddles, 0.0, np.maximum(lo, 0.0))
        if c < 0:
            bad = (a <= 0.0) & (b >= 0.0)          # pole at 0
            if not is_int:
                bad = bad | (a < 0.0)
        elif not is_int:
            bad = a < 0.0                          # negative base, real exponent
            lo = np.maximum(lo, 0.0)
        else:
            bad = np.zeros(np.shape(lo), dtype=bool)
        return _nan_where(bad, lo, hi)
    return rule


def _pow(a, b, c, d):
    """General ``x**y``: for x > 0 (or x ≥ 0, y > 0) it is monotone in each argument
    separately, so its extrema over a box are at the four corners."""
    p1, p2, p3, p4 = np.power(a, c), np.power(a, d), np.power(b, c), np.power(b, d)
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    ok = (a > 0.0) | ((a >= 0.0) & (c > 0.0))
    return _nan_where(~ok, np.maximum(_tdn(lo), 0.0), _tup(hi))


_UNARY = {
    ca.OP_ASSIGN: _assign, ca.OP_NEG: _neg, ca.OP_TWICE: _twice, ca.OP_SQ: _sq,
    ca.OP_FABS: _fabs, ca.OP_SIGN: _sign, ca.OP_INV: _inv, ca.OP_SQRT: _sqrt,
    ca.OP_EXP: _increasing(np.exp, 0.0), ca.OP_LOG: _log,
    ca.OP_TANH: _increasing(np.tanh, -1.0, 1.0),
    ca.OP_ATAN: _increasing(np.arctan, -_HALF_PI_UP, _HALF_PI_UP),
    ca.OP_SINH: _increasing(np.sinh), ca.OP_COSH: _cosh,
    ca.OP_SIN: _trig(np.sin, 0.5), ca.OP_COS: _trig(np.cos, 0.0), ca.OP_TAN: _tan,
}
_BINARY = {
    ca.OP_ADD: _add, ca.OP_SUB: _sub, ca.OP_MUL: _mul, ca.OP_DIV: _div,
    ca.OP_POW: _pow, ca.OP_FMIN: _fmin, ca.OP_FMAX: _fmax,
}
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def _op_name(op: int) -> str:
    return _OP_NAMES.get(op, f"op code {op}").removeprefix("OP_").lower()


# ---------------------------------------------------------------------------
# compilation
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class _Step:
    kind: str            # "input", "const", "unary", "binary", "output"
    out: int             # work slot, or flattened output column for "output"
    args: tuple          # work slots (or flattened input column for "input")
    rule: Callable | None = None
    value: float = 0.0   # constant value ("const")
    op: int = -1         # casadi op code, for the arb evaluator


class IntervalProgram:
    """A CasADi SX Function compiled once for repeated interval evaluation (the
    set-valued hypotheses of the paper — (2), (21)–(23), Theorem 1 — are decided with it).

    Parameters
    ----------
    f : casadi.Function
        An SX Function (an MX Function is expanded) without free variables and
        with dense inputs.  Its inputs, flattened (column-major) and
        concatenated in order, are the ``dim`` box coordinates; its outputs,
        flattened and concatenated, are the ``n_out`` result columns.

    Raises
    ------
    InputError
        Not a Function, free variables, sparse input, or an operation without
        an interval rule (the message names the operation).
    """

    def __init__(self, f: ca.Function):
        if not isinstance(f, ca.Function):
            raise InputError(f"expected a casadi.Function, got {type(f).__name__}", "f")
        if not f.is_a("SXFunction"):
            try:
                f = f.expand()
            except RuntimeError as exc:
                raise InputError(f"cannot expand {f.name()} into an SX Function: {exc}", "f") from None
        if f.has_free():
            raise InputError(f"{f.name()} has free variables {f.get_free()}", "f")
        self.function = f
        in_offsets, names = [], []
        dim = 0
        for i in range(f.n_in()):
            sp = f.sparsity_in(i)
            if not sp.is_dense():
                raise InputError(f"input {f.name_in(i)!r} must be dense", "f")
            in_offsets.append(dim)
            n = sp.numel()
            names += [f.name_in(i)] if n == 1 else [f"{f.name_in(i)}[{j}]" for j in range(n)]
            dim += n
        out_offsets, n_out, out_positions = [], 0, []
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            out_offsets.append(n_out)
            out_positions.append(sp.find())   # column-major linear index of each nonzero
            n_out += sp.numel()
        self.dim, self.n_out, self.input_names = dim, n_out, tuple(names)
        self.steps = self._compile(f, in_offsets, out_offsets, out_positions)
        #: Flattened input columns the outputs depend on structurally (CasADi emits an
        #: input instruction only for those).
        self.used_inputs = tuple(sorted({s.args[0] for s in self.steps if s.kind == "input"}))

    @staticmethod
    def _compile(f, in_offsets, out_offsets, out_positions) -> tuple:
        """Translate the instructions into steps.  Two specialisations keep enclosures
        tight and cheap: products with a constant, and monomials — CasADi writes ``x^3``
        as ``x*sq(x)``, whose naive enclosure suffers from the dependency problem, so
        products and squares of powers of one slot are evaluated as ``x^n`` directly."""
        steps = []
        consts = {}   # work slot -> constant value it currently holds
        mono = {}     # work slot -> (base slot, n): the slot holds base**n
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            ins, outs = f.instruction_input(k), f.instruction_output(k)
            if op == ca.OP_OUTPUT:
                col = out_offsets[outs[0]] + out_positions[outs[0]][outs[1]]
                steps.append(_Step("output", col, (ins[0],), op=op))
                continue
            out = outs[0]
            power = None
            if op == ca.OP_INPUT:
                step = _Step("input", out, (in_offsets[ins[0]] + ins[1],), op=op)
            elif op == ca.OP_CONST:
                # a non-finite constant is what CasADi's folding leaves of an undefined
                # operation (pi/0, log(0)...): treat it as a domain violation
                value = float(f.instruction_constant(k))
                step = _Step("const", out, (), value=value if math.isfinite(value) else _NAN,
                             op=op)
            elif op in (ca.OP_CONSTPOW, ca.OP_POW) and ins[1] in consts:
                c = consts[ins[1]]
                step = _Step("unary", out, (ins[0],), _constpow(c), op=ca.OP_CONSTPOW, value=c)
            elif op == ca.OP_CONSTPOW:
                step = _Step("binary", out, tuple(ins), _pow, op=ca.OP_POW)
            elif op == ca.OP_MUL and (ins[0] in consts or ins[1] in consts):
                slot, other = (ins[0], ins[1]) if ins[0] in consts else (ins[1], ins[0])
                step = _Step("unary", out, (other,), _mul_const(consts[slot]), op=op,
                             value=consts[slot])
            elif op in (ca.OP_MUL, ca.OP_SQ):
                (b1, n1), (b2, n2) = (mono.get(i, (i, 1)) for i in (ins[0], ins[-1]))
                if op == ca.OP_SQ:
                    b2, n2 = b1, n1
                if b1 == b2:
                    n = n1 + n2
                    power = (b1, n)
                    step = (_Step("unary", out, (b1,), _sq, op=ca.OP_SQ) if n == 2 else
                            _Step("unary", out, (b1,), _constpow(float(n)), op=ca.OP_CONSTPOW,
                                  value=float(n)))
                elif op == ca.OP_SQ:
                    step = _Step("unary", out, (ins[0],), _sq, op=op)
                else:
                    step = _Step("binary", out, (ins[0], ins[1]), _mul, op=op)
            elif op in _UNARY:
                step = _Step("unary", out, (ins[0],), _UNARY[op], op=op)
            elif op in _BINARY:
                step = _Step("binary", out, (ins[0], ins[1]), _BINARY[op], op=op)
            else:
                raise InputError(f"operation {_op_name(op)!r} (casadi.{_OP_NAMES.get(op, op)}) "
                                 f"in {f.name()} has no interval rule", "f")
            steps.append(step)
            # bookkeeping: the slot `out` now holds a new value
            consts.pop(out, None)
            mono = {s: bn for s, bn in mono.items() if s != out and bn[0] != out}
            if op == ca.OP_CONST:
                consts[out] = step.value
            if power is not None and power[0] != out:
                mono[out] = power
        return tuple(steps)

    # -- evaluation ----------------------------------------------------------
    def _check_bounds(self, lower, upper):
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        if lo.ndim == 1:
            lo = lo[None, :]
        if hi.ndim == 1:
            hi = hi[None, :]
        if lo.ndim != 2 or lo.shape[1] != self.dim or lo.shape != hi.shape:
            raise InputError(f"lower and upper must have shape (N, {self.dim}), got "
                             f"{np.shape(lower)} and {np.shape(upper)}", "lower")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError("box bounds must be finite numbers (no NaN/inf)", "lower")
        if np.any(lo > hi):
            raise InputError("lower exceeds upper in some box", "lower")
        return lo, hi

    def evaluate(self, lower, upper):
        """Enclosures of all outputs over ``N`` boxes.

        Parameters
        ----------
        lower, upper : array_like, shape (N, dim) (or (dim,))
            Finite bounds of the boxes.

        Returns
        -------
        lo, hi : ndarray, shape (N, n_out)
            Rigorous bounds: every real value of output ``j`` over box ``i`` lies
            in ``[lo[i, j], hi[i, j]]``.  ``[-inf, inf]`` where ``domain`` is set.
        domain : ndarray of bool, shape (N, n_out)
            True where the box may leave the domain of some operation (see the
            module docstring); the output may then be undefined somewhere in the box.
        """
        lo_in, hi_in = self._check_bounds(lower, upper)
        n = lo_in.shape[0]
        out_lo = np.zeros((n, self.n_out))
        out_hi = np.zeros((n, self.n_out))
        wlo: dict = {}
        whi: dict = {}
        with np.errstate(all="ignore"):
            for s in self.steps:
                if s.kind == "unary":
                    i = s.args[0]
                    wlo[s.out], whi[s.out] = s.rule(wlo[i], whi[i])
                elif s.kind == "binary":
                    i, j = s.args
                    wlo[s.out], whi[s.out] = s.rule(wlo[i], whi[i], wlo[j], whi[j])
                elif s.kind == "input":
                    wlo[s.out], whi[s.out] = lo_in[:, s.args[0]], hi_in[:, s.args[0]]
                elif s.kind == "const":
                    wlo[s.out] = whi[s.out] = np.float64(s.value)
                else:  # output
                    out_lo[:, s.out] = wlo[s.args[0]]
                    out_hi[:, s.out] = whi[s.args[0]]
        domain = np.isnan(out_lo) | np.isnan(out_hi)
        out_lo[domain] = -_INF
        out_hi[domain] = _INF
        return out_lo, out_hi, domain

    def point_enclosure(self, x: Sequence[float], prec: int = 128) -> list:
        """Arb-ball enclosures of the outputs at one exact point ``x`` (see
        :func:`point_enclosure`)."""
        from flint import arb, ctx

        point = np.asarray(x, dtype=float).reshape(-1)
        if point.shape != (self.dim,) or not np.all(np.isfinite(point)):
            raise InputError(f"x must be {self.dim} finite numbers, got {x!r}", "x")
        old = ctx.prec
        ctx.prec = int(prec)
        try:
            w: dict = {}
            out = [arb(0)] * self.n_out
            for s in self.steps:
                if s.kind == "input":
                    w[s.out] = arb(float(point[s.args[0]]))
                elif s.kind == "const":
                    w[s.out] = arb(s.value) if math.isfinite(s.value) else arb.nan()
                elif s.kind == "output":
                    out[s.out] = w[s.args[0]]
                else:
                    w[s.out] = _arb_step(s, *[w[i] for i in s.args])
            return out
        finally:
            ctx.prec = old


def _arb_pow(x, y):
    """C ``pow`` semantics on balls: integer exponents allowed for negative bases."""
    from flint import arb

    if y.is_exact() and y.is_integer():
        n = int(y.unique_fmpz())
        if n < 0 and x.contains(0):
            return arb.nan()
        return x ** n
    if x < 0 or (x.contains(0) and not y > 0):
        return arb.nan()
    if x.is_zero():
        return arb(0)
    return x ** y


def _arb_sign(x):
    from flint import arb

    if x > 0:
        return arb(1)
    if x < 0:
        return arb(-1)
    if x.is_zero():
        return arb(0)
    return arb(0, 1)


def _arb_inv(x):
    from flint import arb

    return arb.nan() if x.contains(0) else 1 / x


def _arb_div(x, y):
    from flint import arb

    return arb.nan() if y.contains(0) else x / y


def _arb_sqrt(x):
    from flint import arb

    return x.sqrt() if x >= 0 else arb.nan()


def _arb_log(x):
    from flint import arb

    return x.log() if x > 0 else arb.nan()


_ARB_UNARY = {
    ca.OP_ASSIGN: lambda x: x, ca.OP_NEG: lambda x: -x, ca.OP_TWICE: lambda x: 2 * x,
    ca.OP_SQ: lambda x: x * x, ca.OP_FABS: abs, ca.OP_SIGN: _arb_sign, ca.OP_INV: _arb_inv,
    ca.OP_SQRT: _arb_sqrt, ca.OP_EXP: lambda x: x.exp(), ca.OP_LOG: _arb_log,
    ca.OP_TANH: lambda x: x.tanh(), ca.OP_ATAN: lambda x: x.atan(),
    ca.OP_SINH: lambda x: x.sinh(), ca.OP_COSH: lambda x: x.cosh(),
    ca.OP_SIN: lambda x: x.sin(), ca.OP_COS: lambda x: x.cos(), ca.OP_TAN: lambda x: x.tan(),
}
_ARB_BINARY = {
    ca.OP_ADD: lambda x, y: x + y, ca.OP_SUB: lambda x, y: x - y,
    ca.OP_MUL: lambda x, y: x * y, ca.OP_DIV: _arb_div, ca.OP_POW: _arb_pow,
    ca.OP_FMIN: lambda x, y: x.min(y), ca.OP_FMAX: lambda x, y: x.max(y),
}


def _arb_step(s: _Step, *args):
    """One instruction in ball arithmetic (same semantics as the interval rules)."""
    from flint import arb

    if len(args) == 2:
        return _ARB_BINARY[s.op](*args)
    if s.op in (ca.OP_CONSTPOW, ca.OP_POW):      # constant exponent folded at compile time
        return _arb_pow(args[0], arb(s.value))
    if s.op == ca.OP_MUL:                        # multiplication by a compile-time constant
        return args[0] * arb(s.value)
    return _ARB_UNARY[s.op](args[0])


def _program(f) -> IntervalProgram:
    return f if isinstance(f, IntervalProgram) else IntervalProgram(f)


def interval_eval(f: ca.Function, lower, upper):
    """Rigorous enclosures of the outputs of ``f`` over ``N`` boxes.

    Parameters
    ----------
    f : casadi.Function or IntervalProgram
        SX Function; its inputs, flattened (column-major) and concatenated in
        order, have ``dim`` entries.
    lower, upper : array_like, shape (N, dim)
        Box bounds (finite, ``lower <= upper``).

    Returns
    -------
    lo, hi : ndarray, shape (N, n_out)
        Outputs flattened and concatenated; every real value over box ``i``
        lies in ``[lo[i], hi[i]]``.  Where some operation may be undefined on the
        box (log/sqrt of non-positive/negative values, division by an interval
        containing 0, ...) the enclosure is ``[-inf, inf]``; use
        :meth:`IntervalProgram.evaluate` to get the flag itself.
    """
    lo, hi, _ = _program(f).evaluate(lower, upper)
    return lo, hi


def point_enclosure(f: ca.Function, x: Sequence[float], prec: int = 128) -> list:
    """Rigorous arb-ball values of the outputs of ``f`` at the exact point ``x``.

    Every operation is evaluated in python-flint ball arithmetic at ``prec``
    bits, so exact cases stay exact (``1 − exp(0)`` is the ball ``0 ± 0``).
    Outside the domain of an operation the ball is NaN.
    """
    return _program(f).point_enclosure(x, prec)


# ---------------------------------------------------------------------------
# branch and bound
# ---------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class ProofResult:
    """Outcome of :func:`prove` for ``f(x) <relation> bound for all x in box``.

    Attributes
    ----------
    verdict : {"proved", "refuted", "undecided"}
    holds : bool or None
        True (proved), False (refuted), None (undecided).
    relation, bound : str, float
        The statement decided.
    names : tuple of str
        Box axis names (the order of the box arrays and of ``witness``).
    n_boxes : int
        Boxes processed (interval evaluations of ``f``).
    n_proved_boxes : int
        Boxes on which the relation was proved.
    min_margin : float or None
        Rigorous lower bound of the margin ``f − bound`` (for ``>``/``>=``) or
        ``bound − f`` (for ``<``/``<=``) over the proved region; None if nothing
        was proved.
    witness : dict or None
        A point violating the relation (axis name -> value), confirmed by plain
        float evaluation of the CasADi Function *and* by a rigorous arb-ball
        evaluation (or lying in a box whose interval enclosure violates the
        relation everywhere).
    witness_value : float or None
        Plain float value of ``f`` at the witness.
    proved_boxes, refuted_boxes, undecided_boxes : ndarray, shape (k, 2, dim)
        ``[lower, upper]`` of the boxes where the relation was proved, where it
        is violated everywhere, and which are left undecided (for plots).
    elapsed_seconds : float
    reason : str
        Human-readable explanation of the verdict.
    proof : CoverProof or None
        The bisection tree of the search when the verdict is "proved" (re-check it
        with :func:`replay_proof`, no search and no time budget); None otherwise.
    """

    verdict: str
    holds: bool | None
    relation: str
    bound: float
    names: tuple
    n_boxes: int
    n_proved_boxes: int
    min_margin: float | None
    witness: dict | None
    witness_value: float | None
    proved_boxes: np.ndarray = field(repr=False)
    refuted_boxes: np.ndarray = field(repr=False)
    undecided_boxes: np.ndarray = field(repr=False)
    elapsed_seconds: float = 0.0
    reason: str = ""
    proof: CoverProof | None = None

    @property
    def is_proved(self) -> bool:
        return self.verdict == "proved"

    @property
    def is_refuted(self) -> bool:
        return self.verdict == "refuted"

    @property
    def method(self) -> str:
        """How the verdict was obtained: ``"proved"`` (interval branch and bound)."""
        return "proved"

    def to_dict(self) -> dict:
        """All fields except the box arrays, which are replaced by their counts; the
        proof as :meth:`CoverProof.to_dict` (or None)."""
        d = dataclass_to_dict(self, exclude=("proved_boxes", "refuted_boxes", "undecided_boxes",
                                             "proof"))
        d["method"] = self.method
        d["n_refuted_boxes"] = int(len(self.refuted_boxes))
        d["n_undecided_boxes"] = int(len(self.undecided_boxes))
        d["proof"] = None if self.proof is None else self.proof.to_dict()
        return d

    def __repr__(self) -> str:
        margin = "none" if self.min_margin is None else f"{self.min_margin:.6g}"
        proof = "none" if self.proof is None else f"{self.proof.n_leaves} leaves"
        return (f"ProofResult({self.verdict}: f {self.relation} {self.bound:g} on "
                f"{'×'.join(self.names)}, {self.n_boxes} boxes, {self.n_proved_boxes} proved, "
                f"{len(self.refuted_boxes)} refuted, {len(self.undecided_boxes)} undecided, "
                f"min margin {margin}, proof {proof})")


class _Margin:
    """Margin of ``f <relation> bound`` in the direction of the relation."""

    def __init__(self, relation: str, bound: float):
        self.sign = 1.0 if relation in (">", ">=") else -1.0
        self.strict = relation in (">", "<")
        self.bound = bound

    def bounds(self, lo, hi):
        """Rigorous enclosure of the margin from an enclosure of f."""
        with np.errstate(all="ignore"):
            if self.sign > 0:
                return _sum_dn(lo, -self.bound), _sum_up(hi, -self.bound)
            return _sum_dn(self.bound, -hi), _sum_up(self.bound, -lo)

    def holds(self, m_lo):
        return m_lo > 0.0 if self.strict else m_lo >= 0.0

    def violated(self, m_hi):
        return m_hi <= 0.0 if self.strict else m_hi < 0.0

    def value(self, v):
        return self.sign * (v - self.bound)


def _plain_value(f: ca.Function, x: np.ndarray) -> float:
    """Plain float evaluation of the scalar output of ``f`` by CasADi itself."""
    args, pos = [], 0
    for i in range(f.n_in()):
        sp = f.sparsity_in(i)
        n = sp.numel()
        args.append(ca.DM(np.reshape(x[pos:pos + n], (sp.size1(), sp.size2()), order="F")))
        pos += n
    res = f.call(args)
    for r in res:
        if r.numel():
            return float(ca.DM(r).full().ravel(order="F")[0])
    return 0.0


def _confirm_witness(prog: IntervalProgram, margin: _Margin, x: np.ndarray):
    """Check a candidate counterexample: plain float *and* arb must both violate.

    Returns the plain float value if confirmed, else None.
    """
    from flint import arb

    value = _plain_value(prog.function, x)
    if not math.isfinite(value):
        return None
    mv = margin.value(value)
    if not (mv <= 0.0 if margin.strict else mv < 0.0):
        return None
    for prec in (128, 512):
        ball = prog.point_enclosure(x, prec)[0]
        if not ball.is_finite():
            continue
        mb = (ball - arb(margin.bound)) if margin.sign > 0 else (arb(margin.bound) - ball)
        if (mb <= 0) if margin.strict else (mb < 0):
            return value
    return None


def _check_prove_args(prog: IntervalProgram, box, relation, bound, max_boxes, max_seconds, min_width,
                      split_axes) -> tuple:
    """Validate the arguments of :func:`prove`.

    Returns
    -------
    bound : float
    min_width : float
        The relative minimum width (default ``2**-40``).
    split_idx : ndarray of int
        Indices of the axes that may be bisected.
    """
    if not isinstance(box, Box):
        raise InputError(f"box must be a nmpnn_design.core.sets.Box, got {type(box).__name__}", "box")
    if prog.n_out != 1:
        raise InputError(f"prove needs a scalar-output Function, got {prog.n_out} outputs", "f")
    if box.dim != prog.dim:
        raise InputError(f"box has {box.dim} axes {box.names} but f has {prog.dim} inputs "
                         f"{prog.input_names}", "box")
    if relation not in RELATIONS:
        raise InputError(f"relation must be one of {RELATIONS}, got {relation!r}", "relation")
    try:
        bound = float(bound)
    except (TypeError, ValueError):
        raise InputError(f"bound must be a number, got {bound!r}", "bound") from None
    if not math.isfinite(bound):
        raise InputError(f"bound must be finite, got {bound}", "bound")
    if int(max_boxes) < 1:
        raise InputError(f"max_boxes must be >= 1, got {max_boxes}", "max_boxes")
    if max_seconds is not None and not float(max_seconds) > 0:
        raise InputError(f"max_seconds must be > 0, got {max_seconds}", "max_seconds")
    min_width = 2.0 ** -40 if min_width is None else float(min_width)
    if not 0.0 <= min_width < 1.0:
        raise InputError(f"min_width must be in [0, 1), got {min_width}", "min_width")
    split_idx = np.array(prog.used_inputs if split_axes is None else
                         [box.index(a) for a in split_axes], dtype=int)
    return bound, min_width, split_idx


class _BranchAndBound:
    """State of one :func:`prove` search: the queue of boxes, the findings and the bisection tree.

    The bisection tree (recorded for the CoverProof): every queued box has a node id
    (the root is 0, children get consecutive ids when created); per batch, the split
    nodes with their axes and the proved leaves with their margin lower bounds.
    """

    def __init__(self, prog: IntervalProgram, box: Box, margin: _Margin, split_idx: np.ndarray,
                 min_width: float):
        self.prog, self.box, self.margin, self.min_width = prog, box, margin, min_width
        widths0 = box.widths.copy()
        self.scale = np.where(widths0 > 0, widths0, _INF)   # zero-width axes are never split
        self.mask_axes = np.zeros(box.dim, dtype=bool)
        self.mask_axes[split_idx] = True
        self.proved, self.refuted, self.final = [], [], []
        self.min_margin = _INF
        self.n_boxes = 0
        self.witness_x, self.witness_value = None, None
        self.domain_points = 0
        self.q_lo, self.q_hi = box.lower[None, :].copy(), box.upper[None, :].copy()
        self.q_id = np.zeros(1, dtype=np.int64)
        self.n_nodes = 1
        self.split_log, self.leaf_log = [], []

    def search(self, points: np.ndarray):
        """Rigorous point enclosures at ``points``; confirm the most violating few."""
        if self.witness_x is not None or len(points) == 0:
            return
        lo, hi, dom = self.prog.evaluate(points, points)
        self.domain_points += int(dom[:, 0].sum())
        m_lo, m_hi = self.margin.bounds(lo[:, 0], hi[:, 0])
        with np.errstate(all="ignore"):
            approx = 0.5 * (m_lo + m_hi)
        cand = np.flatnonzero((approx <= 0.0) & ~dom[:, 0])
        for i in cand[np.argsort(approx[cand])][:4]:
            value = _confirm_witness(self.prog, self.margin, points[i])
            if value is not None:
                self.witness_x, self.witness_value = points[i].copy(), value
                return

    def probe(self, seed: int):
        """Search counterexamples at the corners (up to 12 axes), the centre and 64 random points of the box."""
        rng = np.random.default_rng(seed)
        probes = [self.box.center[None, :], self.box.sample(64, rng)]
        if self.box.dim <= 12:
            probes.insert(0, self.box.corners())
        self.search(np.concatenate(probes))

    def run(self, max_boxes, max_seconds, batch_size: int, exhaustive: bool, start: float) -> str:
        """Process the queue batch by batch until it is empty or a budget or a counterexample stops it.

        Returns the reason of the stop, ``""`` when the queue ran empty.
        """
        while len(self.q_lo):
            if self.witness_x is not None and not exhaustive:
                return "counterexample found"
            if self.n_boxes >= max_boxes:
                return f"box budget max_boxes={max_boxes} exhausted"
            if max_seconds is not None and time.perf_counter() - start > max_seconds:
                return f"time budget max_seconds={max_seconds} exhausted"
            self._step(min(len(self.q_lo), batch_size, max_boxes - self.n_boxes))
        return ""

    def _step(self, take: int):
        """Evaluate the first ``take`` queued boxes: record the proved and refuted ones, bisect the others."""
        b_lo, b_hi, b_id = self.q_lo[:take], self.q_hi[:take], self.q_id[:take]
        self.q_lo, self.q_hi, self.q_id = self.q_lo[take:], self.q_hi[take:], self.q_id[take:]
        self.n_boxes += take
        lo, hi, _ = self.prog.evaluate(b_lo, b_hi)
        m_lo, m_hi = self.margin.bounds(lo[:, 0], hi[:, 0])
        ok = self.margin.holds(m_lo)
        bad = self.margin.violated(m_hi) & ~ok
        if ok.any():
            self.proved.append(np.stack([b_lo[ok], b_hi[ok]], axis=1))
            self.min_margin = min(self.min_margin, float(m_lo[ok].min()))
            self.leaf_log.append((b_id[ok], m_lo[ok]))
        if bad.any():
            self.refuted.append(np.stack([b_lo[bad], b_hi[bad]], axis=1))
            if self.witness_x is None:
                # the enclosure violates the relation on the whole box: any point is a witness
                self.witness_x = 0.5 * (b_lo[bad][0] + b_hi[bad][0])
                self.witness_value = _plain_value(self.prog.function, self.witness_x)
        rest = ~(ok | bad)
        if rest.any():
            self._bisect(b_id[rest], b_lo[rest], b_hi[rest])

    def _bisect(self, u_id: np.ndarray, u_lo: np.ndarray, u_hi: np.ndarray):
        """Search their midpoints, then queue both halves of the undecided boxes along their widest split axis.

        Boxes already at the minimum width on every split axis are set aside as final (undecided).
        """
        mid = 0.5 * (u_lo + u_hi)
        self.search(mid)
        rel = np.where(self.mask_axes, (u_hi - u_lo) / self.scale, -1.0)
        axis = np.argmax(rel, axis=1)
        small = rel[np.arange(len(axis)), axis] <= self.min_width
        if small.any():
            self.final.append(np.stack([u_lo[small], u_hi[small]], axis=1))
        keep = ~small
        s_lo, s_hi, s_ax, s_mid = u_lo[keep], u_hi[keep], axis[keep], mid[keep]
        rows = np.arange(len(s_ax))
        left_hi = s_hi.copy()
        left_hi[rows, s_ax] = s_mid[rows, s_ax]
        right_lo = s_lo.copy()
        right_lo[rows, s_ax] = s_mid[rows, s_ax]
        self.q_lo = np.concatenate([self.q_lo, s_lo, right_lo])
        self.q_hi = np.concatenate([self.q_hi, left_hi, s_hi])
        # children ids: the left ones n_nodes .. n_nodes+k-1, then the right ones
        self.split_log.append((u_id[keep], s_ax, self.n_nodes))
        self.q_id = np.concatenate([self.q_id, np.arange(self.n_nodes, self.n_nodes + 2 * len(s_ax))])
        self.n_nodes += 2 * len(s_ax)

    def result(self, relation: str, bound: float, stop_reason: str, start: float) -> ProofResult:
        """The verdict, its reason and (when proved) the :class:`CoverProof`, as a :class:`ProofResult`."""
        box = self.box
        if len(self.q_lo):
            self.final.append(np.stack([self.q_lo, self.q_hi], axis=1))
        empty = np.zeros((0, 2, box.dim))
        proved_b = np.concatenate(self.proved) if self.proved else empty
        refuted_b = np.concatenate(self.refuted) if self.refuted else empty
        undecided_b = np.concatenate(self.final) if self.final else empty
        n_proved = len(proved_b)
        statement = f"f {relation} {bound:g} on the box"
        proof = None
        if self.witness_x is not None:
            verdict, holds = "refuted", False
            reason = (f"{statement} fails at {_fmt_point(box.names, self.witness_x)}: "
                      f"f = {self.witness_value:.6g} (confirmed by plain float and rigorous evaluation)")
        elif len(undecided_b) == 0 and len(refuted_b) == 0:
            verdict, holds = "proved", True
            reason = (f"{statement} proved on {n_proved} boxes; rigorous margin >= {self.min_margin:.6g}")
            proof = _cover_proof(box, relation, bound, self.n_nodes, self.split_log, self.leaf_log)
        else:
            verdict, holds = "undecided", None
            why = stop_reason or ("boxes reached the minimum width "
                                  f"{self.min_width:g} (relative) without a decision")
            reason = (f"{statement} undecided: {why}; {len(undecided_b)} boxes left undecided, "
                      f"{n_proved} proved, no counterexample found")
            if self.domain_points:
                reason += (f"; f is undefined (outside the domain of some operation) at "
                           f"{self.domain_points} probed points")
        return ProofResult(
            verdict=verdict, holds=holds, relation=relation, bound=bound, names=box.names,
            n_boxes=self.n_boxes, n_proved_boxes=n_proved,
            min_margin=None if n_proved == 0 else float(self.min_margin),
            witness=None if self.witness_x is None else dict(zip(box.names, map(float, self.witness_x))),
            witness_value=None if self.witness_value is None else float(self.witness_value),
            proved_boxes=proved_b, refuted_boxes=refuted_b, undecided_boxes=undecided_b,
            elapsed_seconds=time.perf_counter() - start, reason=reason, proof=proof)


def prove(f: ca.Function, box: Box, relation: str = ">", bound: float = 0.0, *,
          max_boxes: int = PROOF_BOXES, max_seconds: float | None = None, min_width: float | None = None,
          split_axes: Sequence[str] | None = None, exhaustive: bool = False,
          batch_size: int = 8192, seed: int = 0) -> ProofResult:
    """Decide ``f(x) <relation> bound`` for all ``x`` in ``box`` by branch and bound.

    Each box is enclosed with :func:`interval_eval`; boxes whose enclosure
    satisfies the relation are *proved*, boxes whose enclosure violates it
    everywhere are *refuted*, the others are bisected along their widest axis
    (relative to the initial box).  Meanwhile counterexamples are searched
    actively: the corners, the centre and random points of the initial box and
    the midpoint of every undecided box are evaluated, and a point counts as a
    refutation only if the plain float value of ``f`` (CasADi) violates the
    relation and an arb-ball evaluation confirms it rigorously.

    Parameters
    ----------
    f : casadi.Function or IntervalProgram
        Scalar-output SX Function; ``box`` axes map to its flattened inputs in order.
    box : Box
        The set (its axis count must equal the number of inputs of ``f``).
    relation : {">", ">=", "<", "<="}
    bound : float
    max_boxes : int
        Budget of box evaluations: the search, and so its verdict, is the same on every machine.
    max_seconds : float, optional
        An extra wall-clock cap for interactive exploration (checked between batches; one batch takes
        milliseconds).  Default: none.  No claim of the toolbox uses it: a verdict that depends on the machine's
        speed could not be re-derived by ``verify``.
    min_width : float, optional
        Boxes whose width on every split axis is at most ``min_width`` times the
        initial width are not split further (left undecided).  Default ``2**-40``.
    split_axes : sequence of str, optional
        Axes that may be bisected; default: the axes ``f`` depends on
        (splitting the others cannot tighten anything).  The others keep their
        whole range, so a proved box holds for every value of them (used for
        slice pictures).
    exhaustive : bool
        Keep classifying boxes after a counterexample is found (to map the
        proved / refuted regions); by default the search stops at the first
        confirmed counterexample.
    batch_size : int
        Boxes evaluated per vectorised call.
    seed : int
        Seed of the random probe points (results are reproducible).

    Returns
    -------
    ProofResult
        When proved, ``proof`` holds the bisection tree (:class:`CoverProof`): every
        evaluated box is a node, split nodes with their axis, the proved boxes as
        leaves with their margin lower bounds.  :func:`replay_proof` re-checks it.
    """
    prog = _program(f)
    bound, min_width, split_idx = _check_prove_args(prog, box, relation, bound, max_boxes, max_seconds,
                                                    min_width, split_axes)
    start = time.perf_counter()
    bnb = _BranchAndBound(prog, box, _Margin(relation, bound), split_idx, min_width)
    bnb.probe(seed)
    stop_reason = bnb.run(max_boxes, max_seconds, batch_size, exhaustive, start)
    return bnb.result(relation, bound, stop_reason, start)


def _fmt_point(names, x) -> str:
    return "(" + ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, x)) + ")"


def _fmt_box(names, lo, hi) -> str:
    return "(" + ", ".join(f"{n} ∈ [{a:.6g}, {b:.6g}]" for n, a, b in zip(names, lo, hi)) + ")"


# ---------------------------------------------------------------------------
# stored proofs: the bisection tree of a proved search, and its replay
# ---------------------------------------------------------------------------
def _axis_dtype(dim: int) -> np.dtype:
    """Stored width of an axis index: one byte, two (little endian) above 256 axes."""
    return np.dtype(np.uint8) if dim <= 256 else np.dtype("<u2")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True, eq=False)
class CoverProof:
    """A proof of ``f(x) <relation> bound`` on a box by a cover with sub-boxes.

    The cover is the bisection tree of :func:`prove`: the root is the box, a split
    node is bisected at the midpoint ``0.5·(lo + hi)`` of one axis into a left
    (lower) and a right (upper) child, and each leaf is a sub-box on which the
    interval enclosure of ``f`` satisfies the relation.  The leaves cover the box
    by construction, so re-checking the proof (:func:`replay_proof`) only needs one
    interval evaluation per leaf: no search, no time budget.

    Attributes
    ----------
    names : tuple of str
        Axis names of the box.
    lower, upper : ndarray, shape (dim,)
        The root box.
    relation : {">", ">=", "<", "<="}
    bound : float
        The statement proved: ``f <relation> bound`` on the box.
    tree : ndarray of uint8, shape (n_nodes,)
        The tree in preorder (left child before right): 1 = split node, 0 = leaf.
    axes : ndarray of int, shape (n_splits,)
        Split axis (index into ``names``) of each split node, in preorder.
    leaf_bounds : ndarray of float, shape (n_leaves,), or None
        Certified lower bound of the margin (``f − bound`` for ``>``/``>=``,
        ``bound − f`` for ``<``/``<=``) on each leaf, in preorder, as the search found
        them; not stored (:meth:`to_dict`): a proof read back has None, and
        :func:`replay_proof` recomputes them.

    Notes
    -----
    Compare two proofs by their :meth:`to_dict` (the arrays make ``==`` ambiguous).
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    relation: str
    bound: float
    tree: np.ndarray
    axes: np.ndarray
    leaf_bounds: Optional[np.ndarray] = None

    def __post_init__(self):
        names = tuple(self.names)
        if not names or len(set(names)) != len(names) or not all(
                isinstance(n, str) and n for n in names):
            raise InputError(f"names must be unique non-empty strings, got {names!r}", "names")
        dim = len(names)
        arrays = {}
        for key in ("lower", "upper"):
            try:
                a = np.array(getattr(self, key), dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise InputError(f"{key} must be {dim} numbers", key) from None
            if a.shape != (dim,) or not np.all(np.isfinite(a)):
                raise InputError(f"{key} must be {dim} finite numbers, got {a}", key)
            arrays[key] = a
        if np.any(arrays["lower"] > arrays["upper"]):
            raise InputError("lower exceeds upper on some axis", "lower")
        if self.relation not in RELATIONS:
            raise InputError(f"relation must be one of {RELATIONS}, got {self.relation!r}",
                             "relation")
        if (isinstance(self.bound, (bool, np.bool_))
                or not isinstance(self.bound, (int, float, np.number))
                or not math.isfinite(float(self.bound))):
            raise InputError(f"bound must be a finite number, got {self.bound!r}", "bound")
        for key, kind in (("tree", "iub"), ("axes", "iu"), ("leaf_bounds", "f")):
            if key == "leaf_bounds" and self.leaf_bounds is None:
                continue
            a = np.asarray(getattr(self, key))
            if a.ndim != 1 or (a.dtype.kind not in kind and not (a.size == 0 and kind != "f")):
                raise InputError(f"{key} must be a one-dimensional array of "
                                 f"{'floats' if kind == 'f' else 'integers'}", key)
            arrays[key] = a
        if np.any((arrays["tree"] != 0) & (arrays["tree"] != 1)):
            raise InputError("tree entries must be 0 (leaf) or 1 (split)", "tree")
        if np.any(arrays["axes"] < 0):
            raise InputError("axis indices must be >= 0", "axes")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "bound", float(self.bound))
        for key, dtype in (("lower", float), ("upper", float), ("tree", np.uint8),
                           ("axes", np.int64), ("leaf_bounds", float)):
            if key in arrays:
                object.__setattr__(self, key, _readonly(arrays[key].astype(dtype)))

    @property
    def n_nodes(self) -> int:
        return int(len(self.tree))

    @property
    def n_splits(self) -> int:
        return int(self.tree.sum())

    @property
    def n_leaves(self) -> int:
        return self.n_nodes - self.n_splits

    @property
    def min_margin(self) -> float | None:
        """Smallest leaf margin bound of the search (None without ``leaf_bounds``)."""
        return float(self.leaf_bounds.min()) if self.leaf_bounds is not None and len(self.leaf_bounds) else None

    @property
    def box(self) -> Box:
        return Box(self.names, self.lower, self.upper)

    def to_dict(self) -> dict:
        """Compact lossless JSON form (format ``"bisection-preorder-v2"``).

        Floats are ``float.hex`` strings; ``cover`` is the base64 of the zlib-compressed bytes
        ``numpy.packbits`` of the preorder bits (``n_nodes`` of them, zero padded) followed by the axis
        indices as uint8 (little-endian uint16 for more than 256 axes).  The leaf margin bounds are not
        stored: the replay recomputes every leaf, and soundness rests on that alone.
        """
        raw = np.packbits(self.tree).tobytes() + self.axes.astype(_axis_dtype(len(self.names))).tobytes()
        return {"format": PROOF_FORMAT, "names": list(self.names),
                "lower": [float(v).hex() for v in self.lower],
                "upper": [float(v).hex() for v in self.upper],
                "relation": self.relation, "bound": self.bound.hex(), "n_nodes": self.n_nodes,
                "cover": base64.b64encode(zlib.compress(raw, 9)).decode("ascii")}

    @classmethod
    def from_dict(cls, d: dict) -> "CoverProof":
        """Inverse of :meth:`to_dict`, validated strictly.

        Raises
        ------
        InputError
            Naming the field: not a dict, missing or unknown keys, unknown format,
            wrong types, a float that is not a finite hex float, more than
            :data:`MAX_PROOF_NODES` nodes, bad base64 or zlib data, a cover of another
            length than its ``n_nodes`` imply (checked while decompressing, so a small
            entry cannot expand into a large one), nonzero padding bits, or ``axes`` that
            do not match the tree (see :func:`_tree_problem`).
        """
        if not isinstance(d, dict):
            raise InputError(f"a stored proof must be a dict, got {type(d).__name__}", "proof")
        keys = ("format", "names", "lower", "upper", "relation", "bound", "n_nodes", "cover")
        for key in keys:
            if key not in d:
                raise InputError("missing entry", key)
        unknown = sorted(set(d) - set(keys), key=str)
        if unknown:
            raise InputError(f"unknown entries {unknown}", str(unknown[0]))
        if d["format"] != PROOF_FORMAT:
            raise InputError(f"unknown proof format {d['format']!r}; this version reads "
                             f"{PROOF_FORMAT!r}", "format")
        names = d["names"]
        if not isinstance(names, list) or not names or not all(
                isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
            raise InputError("must be a non-empty list of unique non-empty strings", "names")
        dim = len(names)
        lower, upper = (_read_hex_list(d[k], dim, k) for k in ("lower", "upper"))
        if np.any(lower > upper):
            raise InputError("lower exceeds upper on some axis", "lower")
        if not isinstance(d["relation"], str) or d["relation"] not in RELATIONS:
            raise InputError(f"must be one of {RELATIONS}, got {d['relation']!r}", "relation")
        bound = _read_hex(d["bound"], "bound")
        n_nodes = d["n_nodes"]
        if isinstance(n_nodes, bool) or not isinstance(n_nodes, int) or not 1 <= n_nodes <= MAX_PROOF_NODES \
                or n_nodes % 2 == 0:
            raise InputError(f"must be an odd integer in [1, {MAX_PROOF_NODES}] (a full binary tree), got "
                             f"{n_nodes!r}", "n_nodes")
        axis_dtype = _axis_dtype(dim)
        n_tree = (n_nodes + 7) // 8
        expected = n_tree + (n_nodes - 1) // 2 * axis_dtype.itemsize
        raw = _inflate_exactly(_read_b64(d["cover"], "cover"), expected, "cover")
        bits = np.unpackbits(np.frombuffer(raw[:n_tree], dtype=np.uint8))
        if bits[n_nodes:].any():
            raise InputError("nonzero padding bits after the last node", "cover")
        proof = cls(names=tuple(names), lower=lower, upper=upper, relation=d["relation"],
                    bound=bound, tree=bits[:n_nodes], axes=np.frombuffer(raw[n_tree:], dtype=axis_dtype))
        problem = _tree_problem(proof)
        if problem is not None:
            raise InputError(problem[1], problem[0])
        return proof

    def __repr__(self) -> str:
        margin = "none" if self.min_margin is None else f"{self.min_margin:.6g}"
        root = _fmt_box(self.names, self.lower, self.upper)
        return (f"CoverProof(f {self.relation} {self.bound:g} on {root}: "
                f"{self.n_leaves} leaves, {self.n_splits} splits, min margin {margin})")


def _read_hex(value, key: str) -> float:
    if not isinstance(value, str):
        raise InputError(f"must be a hex float string (float.hex), got {value!r}", key)
    try:
        x = float.fromhex(value)
    except (ValueError, OverflowError):
        raise InputError(f"{value!r} is not a hex float", key) from None
    if not math.isfinite(x):
        raise InputError(f"must be finite, got {value!r}", key)
    return x


def _read_hex_list(values, n: int, key: str) -> np.ndarray:
    if not isinstance(values, list) or len(values) != n:
        raise InputError(f"must be a list of {n} hex floats (one per axis)", key)
    return np.array([_read_hex(v, key) for v in values])


def _read_b64(value, key: str) -> bytes:
    if not isinstance(value, str):
        raise InputError(f"must be a base64 string, got {type(value).__name__}", key)
    try:
        return base64.b64decode(value, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise InputError(f"invalid base64 ({exc})", key) from None


def _inflate_exactly(data: bytes, size: int, key: str) -> bytes:
    """The zlib ``data`` decompressed, which must be exactly ``size`` bytes; at most ``size + 1`` are ever
    produced (a compressed bomb is refused, not expanded)."""
    inflater = zlib.decompressobj()
    try:
        out = inflater.decompress(data, size + 1)
    except zlib.error as exc:
        raise InputError(f"invalid zlib data ({exc})", key) from None
    if len(out) != size or not inflater.eof or inflater.unused_data:
        raise InputError(f"the cover holds {'more than ' if len(out) > size else ''}{len(out)} bytes where its "
                         f"n_nodes imply {size}", key)
    return out


def _tree_problem(proof: CoverProof) -> tuple | None:
    """Is the preorder bit string a full binary tree matching ``axes`` (and ``leaf_bounds``, when present)?

    Walks the bits once: a stack of pending subtrees starts at 1, a node pops one
    and a split node pushes two; the string is a tree iff the stack first empties
    at the last bit.  Returns ``(field, message)`` for the first problem, else None.
    """
    n = proof.n_nodes
    if n == 0:
        return "tree", "empty tree"
    pending = 1 + np.cumsum(2 * proof.tree.astype(np.int64) - 1)   # after each node
    done = np.flatnonzero(pending == 0)
    if len(done) == 0:
        return "tree", (f"incomplete: {int(pending[-1])} subtrees missing after the last "
                        f"of its {n} nodes")
    if done[0] != n - 1:
        return "tree", (f"the tree is complete after node {int(done[0])} but the string has "
                        f"{n} nodes")
    if len(proof.axes) != proof.n_splits:
        return "axes", f"{len(proof.axes)} axis indices for {proof.n_splits} split nodes"
    dim = len(proof.names)
    out = np.flatnonzero(proof.axes >= dim)
    if len(out):
        return "axes", (f"split {int(out[0])} has axis index {int(proof.axes[out[0]])}, but the "
                        f"box has {dim} axes")
    if proof.leaf_bounds is None:
        return None
    if len(proof.leaf_bounds) != proof.n_leaves:
        return "leaf_bounds", f"{len(proof.leaf_bounds)} bounds for {proof.n_leaves} leaves"
    nan = np.flatnonzero(np.isnan(proof.leaf_bounds))
    if len(nan):
        return "leaf_bounds", f"NaN bound of leaf {int(nan[0])}"
    return None


def _cover_proof(box: Box, relation: str, bound: float, n_nodes: int, split_log: list,
                 leaf_log: list) -> CoverProof:
    """The tree recorded by :func:`prove`, renumbered from creation order to preorder.

    ``split_log`` holds per batch ``(ids, axes, first)``: split node ids, their axes,
    and the id of the first child created (left children ``first + j``, right
    children ``first + k + j``); ``leaf_log`` holds ``(ids, margin lower bounds)``.
    Children are split in later batches than their parent, so subtree sizes follow
    from one backward pass over the batches and preorder positions from one forward
    pass (left child at parent + 1, right child after the left subtree).
    """
    size = np.ones(n_nodes, dtype=np.int64)
    for ids, _, first in reversed(split_log):
        k = len(ids)
        size[ids] = 1 + size[first:first + k] + size[first + k:first + 2 * k]
    pos = np.zeros(n_nodes, dtype=np.int64)
    for ids, _, first in split_log:
        k = len(ids)
        pos[first:first + k] = pos[ids] + 1
        pos[first + k:first + 2 * k] = pos[ids] + 1 + size[first:first + k]
    tree = np.zeros(n_nodes, dtype=np.uint8)
    axis_at = np.zeros(n_nodes, dtype=np.int64)
    bound_at = np.zeros(n_nodes)
    for ids, axes, _ in split_log:
        tree[pos[ids]] = 1
        axis_at[pos[ids]] = axes
    for ids, m_lo in leaf_log:
        bound_at[pos[ids]] = m_lo
    split = tree == 1
    return CoverProof(names=box.names, lower=box.lower, upper=box.upper, relation=relation,
                      bound=bound, tree=tree, axes=axis_at[split], leaf_bounds=bound_at[~split])


def _leaf_boxes(proof: CoverProof):
    """Rebuild the leaves of a well-formed tree (see :func:`_tree_problem`) in preorder.

    The right child of split node ``i`` is the next node ``j > i`` with the same
    number of pending subtrees before it (the left subtree keeps more pending), found
    with one stable sort of these small integers (radix sort in numpy).  The boxes are
    then built top-down one tree level at a time with the prover's arithmetic
    (midpoint ``0.5·(lo + hi)``), so the leaves are bit-identical to the proved boxes.

    Returns
    -------
    lo, hi : ndarray, shape (n_leaves, dim), or None
    problem : str or None
        A split of a zero-width axis (the prover never makes one).
    """
    tree = proof.tree
    n = proof.n_nodes
    before = np.concatenate([[1], 1 + np.cumsum(2 * tree[:-1].astype(np.int64) - 1)])
    order = np.argsort(before.astype(np.min_scalar_type(int(before.max()))), kind="stable")
    same = before[order[1:]] == before[order[:-1]]
    right_of = np.full(n, -1, dtype=np.int64)
    right_of[order[:-1][same]] = order[1:][same]
    split_rank = np.cumsum(tree, dtype=np.int64) - 1
    leaf_rank = np.cumsum(1 - tree, dtype=np.int64) - 1
    dim = len(proof.names)
    leaves_lo = np.empty((proof.n_leaves, dim))
    leaves_hi = np.empty((proof.n_leaves, dim))
    idx = np.zeros(1, dtype=np.int64)
    lo, hi = proof.lower[None, :].copy(), proof.upper[None, :].copy()
    while len(idx):
        is_split = tree[idx] == 1
        leaf = ~is_split
        leaves_lo[leaf_rank[idx[leaf]]] = lo[leaf]
        leaves_hi[leaf_rank[idx[leaf]]] = hi[leaf]
        p, p_lo, p_hi = idx[is_split], lo[is_split], hi[is_split]
        ax = proof.axes[split_rank[p]]
        rows = np.arange(len(p))
        a, b = p_lo[rows, ax], p_hi[rows, ax]
        flat = np.flatnonzero(b <= a)
        if len(flat):
            k = flat[0]
            return None, None, (f"split node {int(p[k])} bisects axis {proof.names[ax[k]]!r} "
                                f"of zero width on {_fmt_box(proof.names, p_lo[k], p_hi[k])}")
        mid = 0.5 * (a + b)
        left_hi = p_hi.copy()
        left_hi[rows, ax] = mid
        right_lo = p_lo.copy()
        right_lo[rows, ax] = mid
        idx = np.concatenate([p + 1, right_of[p]])
        lo = np.concatenate([p_lo, right_lo])
        hi = np.concatenate([left_hi, p_hi])
    return leaves_lo, leaves_hi, None


@dataclass(frozen=True, kw_only=True)
class ReplayResult:
    """Outcome of :func:`replay_proof`.

    Attributes
    ----------
    holds : bool
        True iff the stored proof certifies the statement: every leaf satisfies the
        relation by a fresh rigorous interval evaluation.
    reason : str
        One line: what was checked, or what failed and where (leaf index and box).
    witness : dict or None
        The first failing leaf's box (axis name -> ``[lower, upper]``), if a leaf failed.
    n_leaves : int
        Leaves in the stored tree.
    min_margin : float or None
        Recomputed rigorous margin lower bound over all leaves (None unless ``holds``).
    elapsed_seconds : float
    """

    holds: bool
    reason: str
    witness: dict | None = None
    n_leaves: int = 0
    min_margin: float | None = None
    elapsed_seconds: float = 0.0

    @property
    def method(self) -> str:
        """How the verdict was obtained: ``"proved"`` (a rigorous cover of the box)."""
        return "proved"

    def to_dict(self) -> dict:
        return dataclass_to_dict(self) | {"method": self.method}

    def __repr__(self) -> str:
        margin = "none" if self.min_margin is None else f"{self.min_margin:.6g}"
        return (f"ReplayResult(holds={self.holds}, {self.n_leaves} leaves, min margin {margin}, "
                f"{self.elapsed_seconds:.3g} s: {self.reason})")


def replay_proof(f, proof: CoverProof, box: Box | None = None, relation: str | None = None,
                 bound: float | None = None, *, batch_size: int = 65536) -> ReplayResult:
    """Re-check a stored :class:`CoverProof` of ``f <relation> bound`` on a box.

    No search and no time budget, in time linear in the number of leaves:

    1. the statement given by the caller (``box``, ``relation``, ``bound``, any that
       are given) must be exactly the proof's (names, float bounds bit for bit): the
       statement certified is the caller's, not the file's;
    2. the bit string is walked to check the tree is well formed and to rebuild every
       leaf box (:func:`_leaf_boxes`); the leaves cover the root box by construction;
    3. the leaves are evaluated in batches with :meth:`IntervalProgram.evaluate`; each
       must satisfy the relation by its rigorous margin lower bound (``> 0`` for strict
       relations, ``>= 0`` otherwise).

    Soundness rests on step 3's fresh evaluation only (any tree that covers the box with
    leaves that all satisfy the relation is a proof, whoever wrote it).

    Parameters
    ----------
    f : casadi.Function or IntervalProgram
        The scalar-output Function of the statement.
    proof : CoverProof
    box : Box, optional
    relation : {">", ">=", "<", "<="}, optional
    bound : float, optional
    batch_size : int
        Leaves per vectorised evaluation.

    Returns
    -------
    ReplayResult
        ``holds`` False with the reason (and the failing leaf's box) when the proof does
        not certify the statement.

    Raises
    ------
    InputError
        ``f`` is not a scalar-output Function, ``proof`` not a CoverProof, or ``box``,
        ``relation``, ``bound``, ``batch_size`` malformed.
    """
    start = time.perf_counter()
    prog = _program(f)
    if prog.n_out != 1:
        raise InputError(f"replay needs a scalar-output Function, got {prog.n_out} outputs", "f")
    if not isinstance(proof, CoverProof):
        raise InputError(f"proof must be a CoverProof, got {type(proof).__name__}", "proof")
    if box is not None and not isinstance(box, Box):
        raise InputError(f"box must be a nmpnn_design.core.sets.Box, got {type(box).__name__}", "box")
    if relation is not None and relation not in RELATIONS:
        raise InputError(f"relation must be one of {RELATIONS}, got {relation!r}", "relation")
    if bound is not None:
        try:
            bound = float(bound)
        except (TypeError, ValueError):
            raise InputError(f"bound must be a number, got {bound!r}", "bound") from None
    if int(batch_size) < 1:
        raise InputError(f"batch_size must be >= 1, got {batch_size}", "batch_size")

    statement = f"f {proof.relation} {proof.bound:g}"

    def result(holds, reason, witness=None, min_margin=None):
        return ReplayResult(holds=holds, reason=reason, witness=witness,
                            n_leaves=proof.n_leaves, min_margin=min_margin,
                            elapsed_seconds=time.perf_counter() - start)

    proof_box = _fmt_box(proof.names, proof.lower, proof.upper)
    if box is not None and (box.names != proof.names or not np.array_equal(box.lower, proof.lower)
                            or not np.array_equal(box.upper, proof.upper)):
        return result(False, f"the proof covers {proof_box}, not the box asked "
                             f"{_fmt_box(box.names, box.lower, box.upper)}")
    if relation is not None and relation != proof.relation:
        return result(False, f"the proof certifies {statement}, not the relation {relation!r} "
                             "asked")
    if bound is not None and bound != proof.bound:
        return result(False, f"the proof certifies {statement} (bound {proof.bound.hex()}), not "
                             f"the bound {bound!r} ({bound.hex()}) asked")
    if prog.dim != len(proof.names):
        return result(False, f"the proof has {len(proof.names)} axes {proof.names} but f has "
                             f"{prog.dim} inputs {prog.input_names}")
    problem = _tree_problem(proof)
    if problem is not None:
        return result(False, f"malformed proof tree ({problem[0]}): {problem[1]}")
    leaves_lo, leaves_hi, problem = _leaf_boxes(proof)
    if problem is not None:
        return result(False, f"malformed proof tree: {problem}")

    margin = _Margin(proof.relation, proof.bound)
    n = proof.n_leaves
    m_lo = np.empty(n)
    undefined = np.empty(n, dtype=bool)
    for s in range(0, n, int(batch_size)):
        e = min(s + int(batch_size), n)
        lo, hi, dom = prog.evaluate(leaves_lo[s:e], leaves_hi[s:e])
        m_lo[s:e] = margin.bounds(lo[:, 0], hi[:, 0])[0]
        undefined[s:e] = dom[:, 0]
    fails = np.flatnonzero(~margin.holds(m_lo))
    if len(fails):
        k = int(fails[0])
        where = _fmt_box(proof.names, leaves_lo[k], leaves_hi[k])
        witness = {name: [float(a), float(b)]
                   for name, a, b in zip(proof.names, leaves_lo[k], leaves_hi[k])}
        why = (f"{statement} is not proved on leaf {k} of {n} {where}: rigorous margin "
               f"lower bound {m_lo[k]:.6g}"
               + (" (f may be undefined on the leaf)" if undefined[k] else "")
               + f"; {len(fails)} of {n} leaves fail")
        return result(False, why, witness)
    min_margin = float(m_lo.min())
    return result(True, f"replayed {n} leaves: {statement} holds on every leaf, min margin "
                        f"{min_margin:.6g}", min_margin=min_margin)
