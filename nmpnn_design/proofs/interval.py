"""Rigorous interval evaluation of CasADi SX graphs: the interval rules under the prover and the proofs' replay.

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
* :func:`~nmpnn_design.proofs.prover.prove` decides ``f(x) <relation> bound for all x in box`` by
  branch and bound on top of it (:mod:`nmpnn_design.proofs.prover`), and actively searches for
  counterexamples.  A proof comes with its bisection tree
  (:class:`~nmpnn_design.proofs.cover.CoverProof`, a compact lossless JSON form), which
  :func:`~nmpnn_design.proofs.cover.replay_proof` re-checks without any search or time budget: one interval
  evaluation per leaf of the cover (:mod:`nmpnn_design.proofs.cover`).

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

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from ..core.errors import InputError

__all__ = ["IntervalProgram", "RelationMargin", "interval_eval", "point_enclosure", "program_of", "format_point",
           "format_box", "RELATIONS", "LIBM_RELATIVE_WIDENING"]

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

#: The relations :func:`~nmpnn_design.proofs.prover.prove` decides and a stored proof may state.
RELATIONS = (">", ">=", "<", "<=")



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


def program_of(f) -> IntervalProgram:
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
    lo, hi, _ = program_of(f).evaluate(lower, upper)
    return lo, hi


def point_enclosure(f: ca.Function, x: Sequence[float], prec: int = 128) -> list:
    """Rigorous arb-ball values of the outputs of ``f`` at the exact point ``x``.

    Every operation is evaluated in python-flint ball arithmetic at ``prec``
    bits, so exact cases stay exact (``1 − exp(0)`` is the ball ``0 ± 0``).
    Outside the domain of an operation the ball is NaN.
    """
    return program_of(f).point_enclosure(x, prec)



class RelationMargin:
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
        """Where the margin's lower bound proves the relation."""
        return m_lo > 0.0 if self.strict else m_lo >= 0.0

    def violated(self, m_hi):
        """Where the margin's upper bound refutes the relation."""
        return m_hi <= 0.0 if self.strict else m_hi < 0.0

    def value(self, v):
        """The margin of a plain value."""
        return self.sign * (v - self.bound)



def format_point(names, x) -> str:
    """``(x1 = 0.5, x2 = -1)``: a point by coordinate name, for messages."""
    return "(" + ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, x)) + ")"


def format_box(names, lo, hi) -> str:
    """``(x1 ∈ [0, 1], x2 ∈ [-1, 1])``: a box by coordinate name, for messages."""
    return "(" + ", ".join(f"{n} ∈ [{a:.6g}, {b:.6g}]" for n, a, b in zip(names, lo, hi)) + ")"
