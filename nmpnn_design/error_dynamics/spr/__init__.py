"""Strict positive realness: the SPR test (:mod:`.decision`, its exact test :mod:`.exact`, fast routes :mod:`.routes`
and float candidates :mod:`.candidates`), the KYP certificate (33)-(34) (:mod:`.kyp`), synthesis (:mod:`.synthesis`),
plots (:mod:`.plots`); the verdict :mod:`.result`.

Definitions used (Ioannou & Tao 1987; Khalil, *Nonlinear Systems*, Lemma 6.1)
----------------------------------------------------------------------------
For a proper real rational G = N/D (common factors cancelled), with
p(x) = Re[N(j w) D(-j w)] (x = w^2), so that Re G(j w) = p(w^2) / |D(j w)|^2:

* **SPR**: D Hurwitz, Re G(j w) > 0 for every real w, and at infinity
  G(inf) > 0 (relative degree 0) or lim_{w->inf} w^2 Re G(j w) > 0
  (relative degree 1).  Relative degree >= 2 is never SPR.  Equivalently
  G(s - eps) is positive real for some eps > 0.
* **weak SPR**: D Hurwitz and Re G(j w) > 0 for every finite w (no condition at
  infinity).  (s + 3)/((s + 1)(s + 2)) is weak SPR but not SPR: p(x) = 6, so
  Re G(j w) = 6/|D(j w)|^2 > 0 while w^2 Re G(j w) -> 0.
* **PR**: poles in the closed left half-plane, poles on the imaginary axis
  simple with real positive residues, and Re G(j w) >= 0 wherever defined.

Every condition is decided exactly: Routh-Hurwitz in rationals, real roots of
p on [0, inf) by certified root isolation (:func:`nmpnn_design.error_dynamics.polynomials.halfline_roots`),
leading coefficients for the limits.  A frequency grid only draws the plots.
Faster routes give the same verdicts as proofs, never estimates: a KYP certificate proved
in floating point with rigorous error bounds (or ball arithmetic), or a frequency witness
Re G(jw*) < 0 proved by a verified solve (:func:`~.decision.spr_test_ss`, :func:`~.decision.spr_test`; the
``route`` of the result says which decided).

SPR margin
----------
``margin = inf_{w >= 0} (1 + w^2/w_ref^2)^k Re G(j w)`` with k = 1 for relative
degree >= 1 and k = 0 for relative degree 0 (w_ref = 1 rad/s by default).  For
relative degree 1 it is the largest m with Re G(j w) >= m Re[w_ref/(j w + w_ref)]
for all w, i.e. G(s) - m w_ref/(s + w_ref) is still PR; for relative degree 0 it
is the largest m with G - m PR.  It is
finite, includes the limit at infinity, and is > 0 iff (for Hurwitz D and relative
degree <= 1) G is SPR; for a non-Hurwitz denominator or an unstable hidden mode it
is clipped to <= 0.  It is computed from the rigorously isolated critical
points (no grid), in floating point at the end; the verdict never depends on it.

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package imports nothing
itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["candidates", "decision", "exact", "kyp", "plots", "result", "routes", "synthesis"]
