"""Search for a certified design: the paper's design choices tuned for the basin of attraction.

:func:`tune` searches a family of designs around the user's spec (the tunable parameters of
:data:`PARAMETERS`) with scipy's ``differential_evolution`` and returns the best **feasible**
design: one whose claims of kind ``hypothesis`` and ``conclusion`` of the registry all hold
(:mod:`nmpnn_design.claims`: Assumptions 1–3, (7), (13), the error-dynamics structure, SPR,
KYP, and Theorems 1–3) *and* whose closed loop the toolbox's own claims accept
(:func:`closed_loop_acceptance`: ``closed_loop.verdict`` holds, or is undecided on a documented threshold with no
evidence or long run that diverged, failed or drifted).  A candidate that fails or leaves undecided any of them is
infeasible and is never "best so far", whatever its basin.  A law beyond the paper (``robust``,
docs/robust-adaptation.md) cannot meet ``section43.adaptive_law`` nor the theorems resting on it: those are not
required, and its closed-loop verdict must hold.

The objective (maximised, lexicographic)
----------------------------------------
1. the fraction of the (z1, η1) grid of the **user's original operating box** (the spec as given, also when
   ``allow_box`` shrinks the box a candidate's claims are proved on: shrinking the box never enlarges the
   objective) from which the law ``u_L + u_ad − u_R`` converges
   (:func:`~nmpnn_design.closed_loop.basins.classify`: the tail of the run within ``converged_tol`` of the
   origin) over the spec's horizon — an absolute area (:attr:`Candidate.area`, in z1 × η1) on one box;
2. then the size of the candidate's certified box (``allow_box``);
3. then the SPR margin of Ḡ (claim ``section42.spr``);
4. then the chain's tolerable |e| of Section 3 (``KcChoice.tolerable_error``, eq. (13)).

Differential evolution minimises one number, so the tiers are combined as
``−(fraction + (box scale + s(margin)/4 + s(tolerable)/16)/(2.7 G))`` with G the number of grid points and
s(x) = x/(1 + |x|) ∈ (0, 1) for positive x: one more converging grid point outweighs the rest.  An infeasible
candidate scores ``1 + (failing claims)/(required claims + 1)`` (worse than every feasible one, better the fewer
claims fail, so that the population is drawn towards feasibility); a candidate that could not be
built (a spec error, Section 3 impossible) scores 2.  The order of an evaluation: the paper's claims (a failing one
ends it), the closed-loop claims (≈ 5–30 s: local stability along φ, the runs from the certified
region's corners, face centres and interior), the basin.

The family (:data:`PARAMETERS`)
-------------------------------
Each parameter is a factor on the spec's own choice (so one default range serves every plant),
except the leak, the box factors and the law; log-scaled parameters are searched uniformly in log10.  The robust
family (beyond the paper): ``robust_constant`` (σ, ν or the projection bounds) when the spec's law is robust,
``dead_zone`` when it has one, and with ``robust=True`` the law itself (``robust_law``: (47), σ- or
e-modification, starting from :data:`ROBUST_START`).
The polynomial degrees, the network's size and Td are kept: they fix the compiled closed loop's
structure.  ``k_c`` is a factor on the value the toolbox's ``"auto"`` rule chooses for the
candidate's own k and Q1 (a second Section 3 design, cheap: its LP and LMI are memoised).  The
operating box is searched only with ``allow_box=True`` (shrinking the z1 and η ranges, never
growing them); the u-range is never changed.  Every changed number is rounded to six significant
digits before the candidate is evaluated, so the written TOML is exactly the design certified.

Evaluations, parallelism, interruption
--------------------------------------
The search evaluates a whole generation at once through the ``workers`` hook of
``differential_evolution``: the candidates are submitted to an :class:`concurrent.futures.Executor`
(a process pool by default, any executor, or a Dask cluster's ``client.get_executor()``, the same
mechanism as :func:`~nmpnn_design.closed_loop.basins.sweep`); each task carries the base spec's raw dict and
the parameter values (no CasADi object is shipped; a worker builds and compiles its candidate,
the stepper's disk cache is shared).  Every evaluation is kept in :attr:`TuneResult.history` in
this process, so the best feasible design survives a ``KeyboardInterrupt``, a time limit or an
exhausted budget.  Each candidate's compiled stepper (≈140 kB) is deleted from the cache after
its sweep unless ``keep_steppers``; the final design's is kept.

The finishing stage re-evaluates the spec as given ("before") and the best design ("after") on a
finer grid (``final_points``, 20 × 20 by default), builds the best design's full certificate
(including the toolbox's own closed-loop claims), re-verifies it (:func:`~nmpnn_design.claims.verify.
verify_certificate`) and simulates Fig. 2 of both.
"""

from __future__ import annotations

import copy
import math
import os
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from time import perf_counter
from typing import TYPE_CHECKING, Mapping, Optional, Sequence, Union

import numpy as np

from .claims.registry import CERTIFYING_KINDS, REGISTRY, certification
from .core import format as _format
from .core import interrupt
from .core.errors import InputError, NmpnnError
from .core.files import write_text
from .core.memo import Memo
from .core.progress import Progress, Reporter
from .core.validate import positive_integer, positive_number
from .core.verdict import Brief

if TYPE_CHECKING:
    from pathlib import Path

    from .core.figure import Plot
    from .core.types import PathLike
    from .design import Design
    from .model.spec import DesignSpec

__all__ = ["PARAMETERS", "TUNED_LAW", "MIN_POPULATION", "Parameter", "Candidate", "TuneResult",
           "tune", "evaluate_candidate", "tunable_parameters", "check_range"]

#: The law whose basin is the objective.
TUNED_LAW = "L+ad-R"
#: Claim kinds that must all hold for a candidate to be feasible (the paper's hypotheses and its conclusions).
_SIGNIFICANT = 6


# -- the family ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """One tunable design choice.

    Attributes
    ----------
    name : str
    lower, upper : float
        Default search range.
    log : bool
        Searched uniformly in log10.
    description : str
        What the value means (a factor on the spec's choice, or an absolute value).
    touches : tuple of str
        The spec entries it changes (``section.key``; a trailing ``*`` matches a prefix), for the comments of
        the tuned TOML.
    """

    name: str
    lower: float
    upper: float
    log: bool
    description: str
    touches: tuple = ()

    def to_unit(self, value: float, lower: float, upper: float) -> float:
        f = math.log10 if self.log else float
        value = min(max(value, lower), upper)
        return (f(value) - f(lower)) / (f(upper) - f(lower))

    def from_unit(self, x: float, lower: float, upper: float) -> float:
        if self.log:
            return 10 ** (math.log10(lower) + x * (math.log10(upper) - math.log10(lower)))
        return lower + x * (upper - lower)


#: The tunable parameters (the single definition: CLI, docs and the TOML comments derive from it).
PARAMETERS = {p.name: p for p in (
    Parameter("k", 0.5, 2.0, True, "factor on the spec's k of y_d(η) = kη + v(η) (5) (a numeric k only)",
              ("internal.k",)),
    Parameter("Q1", 0.1, 10.0, True, "factor on Q1 of (7): the spec's Q1, else the Q1 the LMI chose for the spec as given",
              ("internal.Q1",)),
    Parameter("k_c", 0.5, 2.0, True, "factor on the k_c that \"auto\" chooses for the candidate's k and Q1 (9), (13)",
              ("internal.k_c",)),
    Parameter("N_L", 0.25, 4.0, True, "factor on N_L (24): the linear compensator's gain", ("error_dynamics.N_L",)),
    Parameter("L_speed", 0.25, 4.0, True, "time scale of N_L/D_L: every pole and zero times the factor, DC gain kept",
              ("error_dynamics.N_L", "error_dynamics.D_L")),
    Parameter("leak", 1e-3, 1.0, True, "the leak ε: D_L's real root of smallest modulus (an integrator) moved to −ε",
              ("error_dynamics.D_L",)),
    Parameter("N_ad", 0.25, 4.0, True, "factor on N_ad (25): the adaptive channel's gain", ("error_dynamics.N_ad",)),
    Parameter("ad_speed", 0.25, 4.0, True, "time scale of N_ad/D_ad: every pole and zero times the factor",
              ("error_dynamics.N_ad", "error_dynamics.D_ad")),
    Parameter("T_speed", 0.25, 4.0, True, "time scale of T(s) (29): its zeros times the factor", ("error_dynamics.T",)),
    Parameter("gamma_w", 0.1, 10.0, True, "factor on the adaptation rate γ_w (47)", ("nn.gamma_w",)),
    Parameter("gamma_v", 0.1, 10.0, True, "factor on the adaptation rate γ_v (47)", ("nn.gamma_v",)),
    Parameter("gamma_phi", 0.01, 10.0, True, "factor on the robust term's rate γ_φ (40)", ("nn.gamma_phi",)),
    Parameter("epsilon", 0.25, 4.0, True, "factor on ε, the tanh smoothing of the robust term (40)", ("nn.epsilon",)),
    Parameter("robust_constant", 0.1, 10.0, True, "factor on the robust law's constant(s): σ, ν or every projection "
              "bound (a robust law only; beyond the paper)", ("nn.sigma", "nn.nu", "nn.bound_*")),
    Parameter("dead_zone", 0.1, 10.0, True, "factor on the dead zone δ on ẽ (a spec with δ > 0 only; beyond the paper)",
              ("nn.dead_zone",)),
    Parameter("robust_law", 0.0, 1.0, False, "the adaptive law: (47), σ- or e-modification (robust only; the unit "
              "interval split evenly among ROBUST_SEARCHED, the spec's projection kept as a fourth choice)",
              ("nn.robust",)),
    Parameter("box_z1", 0.25, 1.0, False, "factor on the z1 range of the operating box (allow_box only)",
              ("sets.z1",)),
    Parameter("box_eta", 0.25, 1.0, False, "factor on every η range of the operating box (allow_box only)",
              ("sets.eta*",)),
)}
_BOX = ("box_z1", "box_eta")
#: The laws ``robust_law`` chooses among (with the spec's own law, when it is a projection: its bounds are the
#: user's, tune does not invent them), and the constant a law starts from when the spec has none (``robust_constant``
#: is a factor on it): σ = 1/s (leakage time constants 1/(γσ) of a second at unit rates), ν = 10.
ROBUST_SEARCHED = ("none", "sigma", "e-mod")
ROBUST_START = {"sigma": {"sigma": 1.0}, "e-mod": {"nu": 10.0}}
#: Smallest population of differential evolution (scipy's initial array needs five members).
MIN_POPULATION = 5


def check_range(name: str, lower: float, upper: float) -> tuple:
    """``(lower, upper)`` as a search range of parameter ``name``, or :class:`InputError` (``parameters``)."""
    p = PARAMETERS[name]
    if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper) or (p.log and lower <= 0):
        raise InputError(f"range of {name!r} must be finite with lower < upper" +
                         (" and lower > 0 (log-scaled)" if p.log else "") + f", got ({lower}, {upper})", "parameters")
    if name == "robust_law" and not (0 <= lower and upper <= 1):
        raise InputError(f"the law is chosen from the unit interval: the range of 'robust_law' must lie in [0, 1], "
                         f"got ({lower}, {upper})", "parameters")
    if name in _BOX and not (0 < lower and upper <= 1):
        raise InputError(f"the box is only shrunk: the range of {name!r} must lie in (0, 1], got ({lower}, {upper})",
                         "parameters")
    return lower, upper


def _smallest_real_root(coeffs) -> Optional[tuple]:
    """``(roots, i)`` when the root of smallest modulus, ``roots[i]``, is real and ≤ 0 (a leak applies), else None."""
    roots = np.roots(np.asarray(coeffs, float))
    if roots.size == 0:
        return None
    i = int(np.argmin(np.abs(roots)))
    return (roots, i) if abs(roots[i].imag) <= 1e-12 and roots[i].real <= 0 else None


def _applies(name: str, raw: Mapping, allow_box: bool, robust: bool = False) -> bool:
    """Whether ``name`` changes anything for the spec ``raw`` (``robust``: the adaptive law is searched too)."""
    ed, nn, internal = raw["error_dynamics"], raw.get("nn", {}), raw.get("internal", {})
    if name in _BOX:
        return allow_box
    if name == "robust_law":
        return robust
    if name == "robust_constant":
        return robust or nn.get("robust", "none") != "none"
    if name == "dead_zone":
        return float(nn.get("dead_zone", 0.0)) > 0
    if name == "k":
        return isinstance(internal.get("k", "lqr"), list)
    if name == "leak":
        return _smallest_real_root(ed["D_L"]) is not None
    if name == "T_speed":
        return len(ed["T"]) > 1
    if name == "epsilon":
        from .model.spec import NNSpec

        return float(nn.get("epsilon", NNSpec().epsilon)) > 0
    return True


def tunable_parameters(spec, *, allow_box: bool = False, robust: bool = False) -> tuple:
    """Names of :data:`PARAMETERS` that change something for ``spec`` (a DesignSpec or its raw dict)."""
    raw = getattr(spec, "raw", spec)
    return tuple(name for name in PARAMETERS if _applies(name, raw, allow_box, robust))


def robust_choices(raw: Mapping) -> tuple:
    """The laws ``robust_law`` chooses among for the spec ``raw``: :data:`ROBUST_SEARCHED`, and the spec's own law
    when it is another (a projection)."""
    own = raw.get("nn", {}).get("robust", "none")
    return ROBUST_SEARCHED + (() if own in ROBUST_SEARCHED else (own,))


def _robust_law(raw: Mapping, x: float) -> str:
    """The law at ``x`` ∈ [0, 1] of ``robust_law``: the unit interval split evenly among :func:`robust_choices`."""
    choices = robust_choices(raw)
    return choices[min(int(x * len(choices)), len(choices) - 1)]


def _apply_robust(nn: dict, values: Mapping) -> None:
    """``robust_law``, ``robust_constant`` and ``dead_zone`` applied to the spec's ``[nn]`` table ``nn`` (in place):
    a new law starts from :data:`ROBUST_START` (the constants of the other laws removed: a spec refuses them)."""
    from .model.spec import ROBUST_CONSTANTS

    law = values.get("robust_law", nn.get("robust", "none"))
    if law != nn.get("robust", "none"):
        for names in ROBUST_CONSTANTS.values():
            for name in names:
                nn.pop(name, None)
        nn.update(ROBUST_START.get(law, {}))
        nn["robust"] = law
    if "robust_constant" in values:
        for name in ROBUST_CONSTANTS[law]:
            nn[name] = _round(float(nn[name]) * values["robust_constant"])
    if "dead_zone" in values:
        nn["dead_zone"] = _round(float(nn["dead_zone"]) * values["dead_zone"])


def _round(value: float) -> float:
    return float(f"{value:.{_SIGNIFICANT}g}")


def _round_all(values) -> list:
    return [_round(v) for v in values]


def _time_scaled(num, den, a: float) -> tuple:
    """N(s/a)/D(s/a), both multiplied by a^deg D (D's leading coefficient kept, DC gain kept)."""
    n_d = len(den) - 1
    scale = lambda coeffs: [c * a ** (n_d - (len(coeffs) - 1 - i)) for i, c in enumerate(coeffs)]
    return scale(num), scale(den)


def _with_leak(den, eps: float) -> list:
    found = _smallest_real_root(den)
    if found is None:
        raise InputError(f"D_L = {list(den)} has no real root of smallest modulus to move to -leak", "parameters")
    roots, i = found
    roots[i] = -eps
    return list(np.real(den[0] * np.poly(roots)))


def apply_parameters(raw: Mapping, values: Mapping, q1_reference=None) -> dict:
    """A copy of the spec's raw dict with the tunable parameters applied (k_c aside: see :func:`tune`);
    changed numbers rounded to six significant digits.

    ``Q1`` is a factor on the spec's Q1, else on ``q1_reference`` (the Q1 that the LMI (7) chose for the
    spec as given, :func:`tune`); a factor of 1 on an unspecified Q1 leaves the spec's own rule.  A given Q1
    makes (7) a Lyapunov equation (for the spec's k the same P1 at factor 1); with ``k = "lqr"`` it also
    enters the choice of k, so there the axis jumps at 1."""
    from .model.spec import NNSpec

    out = copy.deepcopy(dict(raw))
    ed = out["error_dynamics"]
    nn = out.setdefault("nn", {})
    internal = out.setdefault("internal", {})
    v = {name: float(x) for name, x in values.items() if name != "robust_law"}
    _apply_robust(nn, v | ({"robust_law": _robust_law(raw, float(values["robust_law"]))} if "robust_law" in values
                           else {}))
    if "k" in v:
        internal["k"] = _round_all(np.asarray(internal["k"], float) * v["k"])
    if "Q1" in v and ("Q1" in internal or abs(math.log(v["Q1"])) > 1e-9):
        reference = internal.get("Q1", q1_reference)
        if reference is None:
            raise InputError("the Q1 factor needs the spec's Q1 or the Q1 of its design (q1_reference)", "parameters")
        internal["Q1"] = [_round_all(row) for row in np.atleast_2d(np.asarray(reference, float)) * v["Q1"]]
    if "N_L" in v:
        ed["N_L"] = _round_all(np.asarray(ed["N_L"], float) * v["N_L"])
    if "L_speed" in v:
        ed["N_L"], ed["D_L"] = (_round_all(p) for p in _time_scaled(ed["N_L"], ed["D_L"], v["L_speed"]))
    if "leak" in v:
        ed["D_L"] = _round_all(_with_leak(ed["D_L"], v["leak"]))
    if "N_ad" in v:
        ed["N_ad"] = _round_all(np.asarray(ed["N_ad"], float) * v["N_ad"])
    if "ad_speed" in v:
        ed["N_ad"], ed["D_ad"] = (_round_all(p) for p in _time_scaled(ed["N_ad"], ed["D_ad"], v["ad_speed"]))
    if "T_speed" in v:
        T = ed["T"]
        ed["T"] = _round_all(c / v["T_speed"] ** (len(T) - 1 - i) for i, c in enumerate(T))
    for name in ("gamma_w", "gamma_v", "gamma_phi", "epsilon"):
        if name in v:
            nn[name] = _round(float(nn.get(name, getattr(NNSpec(), name))) * v[name])
    sets = out["sets"]
    if "box_z1" in v:
        sets["z1"] = _round_all(np.asarray(sets["z1"], float) * v["box_z1"])
    if "box_eta" in v:
        for name in _eta_names(out):
            sets[name] = _round_all(np.asarray(sets[name], float) * v["box_eta"])
    return out


def _eta_names(raw: Mapping) -> list:
    return [name for name in raw["sets"] if name.startswith("eta")]


# -- one evaluation ---------------------------------------------------------------------------
def _finite(x) -> Optional[float]:
    return float(x) if x is not None and np.ndim(x) == 0 and math.isfinite(float(x)) else None


def _input_sign_margin(claim, kc_choice) -> tuple:
    n = claim.numbers
    if "min_abs_value" in n:
        return "min |∂b/∂u| on the box", _finite(n["min_abs_value"])
    return "−|∂b/∂u| where it takes the other sign", _finite(-abs(n.get("witness_value", math.nan)))


def _contraction_margin(claim, kc_choice) -> tuple:
    n = claim.numbers
    label = "1 − |1 − (∂b/∂u)/(∂b̂/∂u)| of (23)"
    if "contraction_bound" in n:
        return label + ", its proved bound on the box", _finite(1.0 - n["contraction_bound"])
    db, dbhat = n.get("witness_db_du"), n.get("witness_dbhat_du")
    return label + " at the counterexample", (_finite(1.0 - abs(1.0 - db / dbhat)) if db is not None and dbhat
                                              else None)


def _kc_margin(claim, kc_choice) -> tuple:
    if kc_choice is None:
        return None, None
    if kc_choice.tolerable_error is not None:
        return "the chain's tolerable |e| at k_c (> 0 in the feasible set)", _finite(kc_choice.tolerable_error)
    pieces = kc_choice.feasible_intervals
    if not pieces:
        return None, None
    k_c = kc_choice.k_c
    inside = [min(k_c - lo, hi - k_c) for lo, hi in pieces if lo < k_c < hi]
    distance = max(inside) if inside else -min(min(abs(k_c - lo), abs(k_c - hi)) for lo, hi in pieces)
    return "the distance of k_c into the corrected (13) ∩ operating interval (< 0: outside)", _finite(distance)


def _isps_margin(claim, kc_choice) -> tuple:
    n = claim.numbers
    eigs = np.atleast_1d(np.asarray(n.get("linearization_eigenvalues", []), dtype=complex))
    if eigs.size and float(np.max(eigs.real)) >= 0:
        return "−max Re λ of (6) at the origin", _finite(-float(np.max(eigs.real)))
    if claim.holds is True and "tolerable_error" in n:
        return "the certificate's tolerable |e|", _finite(n["tolerable_error"])
    if n.get("e_inner", 1.0) <= 0:
        return "the e-range keeping z1 in its box (E_inner)", _finite(n["e_inner"])
    return None, None          # stable at the origin, y_d in the box, no certificate: no scalar says how far


def _scalar(name: str, label: str, transform=lambda x: x):
    """A margin that is one number of the claim (transformed)."""
    def margin(claim, kc_choice):
        value = claim.numbers.get(name)
        return (label, _finite(transform(value))) if value is not None else (None, None)
    return margin


#: How close a required claim came, from its numbers: claim key -> function(claim, the candidate's k_c choice) ->
#: (what is measured, value), (None, None) without a measure.  Positive: the claim's inequality holds with that room;
#: negative: violated by that much (each in its own units; (23)'s and Assumption 2's at the counterexample the prover
#: found, which need not be the worst point).  The claims without a scalar measure (model.finite, stabilizability,
#: (7)'s LMI, the sector fit, the error dynamics' exact checks, Theorem 2) have none.
CLAIM_MARGINS = {
    "assumption2.input_sign": _input_sign_margin,
    "assumption3.contraction": _contraction_margin,
    "theorem1.kc": _kc_margin,
    "theorem1.isps": _isps_margin,
    "section42.spr": _scalar("margin", "the SPR margin of Ḡ"),
    "section42.kyp": _scalar("decay_rate", "the KYP decay rate"),
    "theorem3.small_gain": _scalar("ratio", "1 − the ratio of (56)", lambda r: 1.0 - r),
}


def claim_margins(claims: Mapping, kc_choice) -> dict:
    """``{claim key: (what, margin)}`` of the claims of :data:`CLAIM_MARGINS` that have a finite margin
    (``kc_choice``: the candidate's :class:`~nmpnn_design.section3.reference.KcChoice`, or None)."""
    out = {}
    for key, claim in claims.items():
        if key in CLAIM_MARGINS:
            label, value = CLAIM_MARGINS[key](claim, kc_choice)
            if value is not None:
                out[key] = (label, value)
    return out


@dataclass(frozen=True, kw_only=True, repr=False)
class Candidate(Brief):
    """One evaluated design.

    Attributes
    ----------
    values : dict
        Parameter values (name -> value), as applied.
    raw : dict
        The candidate's spec (raw dict), exactly as evaluated.
    feasible : bool
        Every claim of :data:`~nmpnn_design.claims.registry.CERTIFYING_KINDS` holds.
    score : float
        The number minimised (module docstring).
    converged, grid : int
        Converging grid points and grid size (0, 0 when infeasible: no sweep is run).
    box_scale : float
        Product of the box factors (1 when the box is not searched): the size of the candidate's operating box
        (where its claims are proved) relative to the spec's.
    area : float or None
        The converged area on the user's original box: ``converged / grid`` × its (z1, η1) area (None when not
        swept).
    spr_margin, tolerable_error : float or None
    verdicts : dict
        Claim key -> ``holds`` / ``fails`` / ``undecided`` for the required claims (and ``closed_loop.verdict`` when
        the closed-loop claims were computed).
    failing : tuple of str
        Required claims that do not hold (not those a law beyond the paper cannot meet), or ``closed_loop.verdict``
        when :func:`closed_loop_acceptance` refused the toolbox's own closed-loop claims.
    closed_loop : dict
        Verdict words of the toolbox's closed-loop claims (local stability, evidence, long runs, verdict), computed
        when every required claim holds.
    beyond_paper : bool
        The adaptive law is not the paper's (47): Theorems 2 and 3 are not required (they cannot hold) and the
        closed-loop verdict must hold (:func:`beyond_paper_claims`).
    margins : dict
        ``{claim key: (what, margin)}`` of the required claims with a scalar measure (:data:`CLAIM_MARGINS`):
        how close a failing claim came, how much room a holding one has.
    reason : str
        Why infeasible (the first failing claim's reason, or the error), or "" when feasible.
    error : str or None
        An error that stopped the evaluation (a spec error naming its parameter, Section 3 impossible,
        or an internal error prefixed "internal:").
    seconds : float
    """

    values: dict
    raw: dict
    feasible: bool
    score: float
    converged: int = 0
    grid: int = 0
    box_scale: float = 1.0
    area: Optional[float] = None
    spr_margin: Optional[float] = None
    tolerable_error: Optional[float] = None
    verdicts: dict = field(default_factory=dict)
    failing: tuple = ()
    closed_loop: dict = field(default_factory=dict)
    beyond_paper: bool = False
    margins: dict = field(default_factory=dict)
    reason: str = ""
    error: Optional[str] = None
    seconds: float = 0.0

    _key_numbers = ("fraction", "spr_margin", "tolerable_error", "seconds")

    @property
    def fraction(self) -> Optional[float]:
        """Converging fraction of the grid (None when infeasible)."""
        return self.converged / self.grid if self.grid else None

    @property
    def rank(self) -> Optional[tuple]:
        """The objective, compared lexicographically (larger is better): (converging fraction, box scale,
        SPR margin, tolerable |e|); None when infeasible."""
        if not self.feasible:
            return None
        finite = lambda x: x if x is not None and math.isfinite(x) else -math.inf
        return (self.fraction or 0.0, self.box_scale, finite(self.spr_margin), finite(self.tolerable_error))

    @property
    def built(self) -> bool:
        """Its claims were computed (False: a spec error, an impossible Section 3 design, an internal error)."""
        return bool(self.verdicts)

    def _headline(self) -> str:
        return "feasible" if self.feasible else f"infeasible ({', '.join(self.failing) or self.error})"

    def to_dict(self) -> dict:
        return {"values": self.values, "feasible": self.feasible, "score": self.score,
                "converged": self.converged, "grid": self.grid, "fraction": self.fraction,
                "box_scale": self.box_scale, "area": self.area, "closed_loop": self.closed_loop,
                "beyond_paper": self.beyond_paper,
                "spr_margin": self.spr_margin, "tolerable_error": self.tolerable_error,
                "verdicts": self.verdicts, "failing": list(self.failing), "reason": self.reason,
                "error": self.error, "seconds": self.seconds}


@dataclass(frozen=True)
class _Settings:
    points: int
    t_final: Optional[float]
    proof_boxes: Optional[int]
    threads: Optional[int]
    keep_steppers: bool
    search_kc: bool
    q1_reference: Optional[tuple] = None
    box: Optional[dict] = None          # the user's original (z1, η1) box: every basin is swept on it


def _squash(x: Optional[float]) -> float:
    return 0.0 if x is None or not math.isfinite(x) or x <= 0 else x / (1.0 + x)


def _score(converged: int, grid: int, margin, tolerable, box_scale: float = 1.0) -> float:
    """The scalar differential evolution minimises: the converging fraction first (one more grid point
    outweighs the rest: each lower term is below 1/(2G)), then box scale, margin and tolerable |e| with
    decreasing weights (an approximation of :attr:`Candidate.rank`, which picks the best exactly)."""
    return -(converged / grid + (box_scale + _squash(margin) / 4 + _squash(tolerable) / 16) / (2.7 * grid))


def required_claims(design) -> dict:
    """The claims of :data:`~nmpnn_design.claims.registry.CERTIFYING_KINDS` of ``design``, by key (registry order, hypothesis logic applied)."""
    earlier = {}
    for definition in REGISTRY:
        if definition.kind in CERTIFYING_KINDS:
            earlier[definition.key] = definition.evaluate(design, earlier)
    return earlier


def closed_loop_claims(design, earlier: Mapping) -> dict:
    """The toolbox's own claims on the closed loop (the registry's other kinds: local stability, the simulation
    evidence, the long runs and the verdict), evaluated after the ``earlier`` ones (:func:`required_claims`)."""
    out = dict(earlier)
    for definition in REGISTRY:
        if definition.key not in out:
            out[definition.key] = definition.evaluate(design, out)
    return {key: claim for key, claim in out.items() if key not in earlier}


def resting_on_the_paper_law() -> frozenset:
    """``section43.adaptive_law`` and every claim resting on it in the registry's graph (Theorems 2 and 3): the
    required claims a law beyond the paper's (47) cannot meet (docs/robust-adaptation.md)."""
    from .claims.registry import graph
    from .claims.theorem2 import AdaptiveLaw

    out, hypotheses = {AdaptiveLaw.key}, graph()
    for definition in REGISTRY:                 # dependency order: a claim's hypotheses come first
        if out & set(hypotheses[definition.key]):
            out.add(definition.key)
    return frozenset(out)


def beyond_paper_claims(design) -> frozenset:
    """:func:`resting_on_the_paper_law` when ``design``'s adaptive law is not (47) (``[nn] robust`` or a dead zone),
    else empty."""
    from .controller.nn import RobustAdaptation

    return frozenset() if RobustAdaptation(design.spec.nn).is_paper else resting_on_the_paper_law()


#: The run classes a candidate may not show, in any run whose bands allow them (long_run.LONG_RUN_CLASSES): a run
#: that failed to integrate is as unknown as a diverged one, and a drifting one has not settled.
REFUSED_RUN_CLASSES = ("diverged", "failed", "drifting")


def closed_loop_acceptance(claims: Mapping, beyond_paper: bool) -> tuple:
    """``(accepted, reason)``: whether the toolbox's own closed-loop claims (:func:`closed_loop_claims`) let a candidate
    be feasible (issue 23 item 6).

    ``closed_loop.verdict`` holds; or, for the paper's law, it is undecided and no run from the certified region may
    have diverged, failed or drifted (the classes of :data:`REFUSED_RUN_CLASSES` are not among any run's possible
    classes): the verdict is then undecided on a documented threshold only (a converged run settles within the band
    of ρ_t = 1, :data:`~nmpnn_design.closed_loop.manifold.POINT_BAND`).  A law beyond the paper has no theorem
    behind it: the verdict must hold.
    """
    from .closed_loop.long_run import mask_classes

    verdict = claims["closed_loop.verdict"]
    if verdict.holds is True:
        return True, ""
    refusal = f"closed_loop.verdict {verdict.verdict_word}: {verdict.reason}"
    if verdict.holds is False or beyond_paper:
        return False, refusal + (" (a law beyond the paper needs it to hold)" if verdict.holds is None else "")
    for i, mask in enumerate(np.atleast_1d(claims["closed_loop.long_runs"].numbers.get("fates", []))):
        found = set(mask_classes(int(mask))) & set(REFUSED_RUN_CLASSES)
        if found:
            return False, f"{refusal} (run {i + 1} may have {', '.join(sorted(found))})"
    return True, ""


#: The memo of the candidates' Designs in this process (:class:`~nmpnn_design.core.memo.Memo`): the candidates of a
#: search share a plant and, unless the box is searched, a box, so the sector fit (2) is proved once.  It is
#: handed to Designs only; the verification of a tuned certificate starts from nothing.
_DESIGN_MEMO = Memo()


def _design_of(raw: dict, settings: _Settings, kc_factor: Optional[float]):
    """(Design, raw) of a candidate: k_c = "auto" first, then the factor on the value it chose (a factor of 1
    keeps "auto": the spec's own rule)."""
    from .design import Design
    from .model.spec import load_spec

    design = Design(load_spec(raw), proof_boxes=settings.proof_boxes, memo=_DESIGN_MEMO)
    if kc_factor is not None and abs(math.log(kc_factor)) > 1e-9 and design.internal_failure is None:
        raw = copy.deepcopy(raw)
        raw["internal"]["k_c"] = _round(design.internal.k_c * kc_factor)
        design = Design(load_spec(raw), proof_boxes=settings.proof_boxes, memo=_DESIGN_MEMO)
    return design, raw


def _basin(design, settings: _Settings, points: int):
    """:meth:`Design.basins` of :data:`TUNED_LAW`; the stepper compiled for it removed unless kept."""
    from .closed_loop.options import SimulationOptions

    options = SimulationOptions(threads=settings.threads)
    try:
        return design.basins(points, t_final=settings.t_final, options=options, progress=False, laws=(TUNED_LAW,),
                         ranges=settings.box, rates=False)
    finally:
        stepper = design.simulator(options=options).stepper
        if stepper is not None and stepper.compiled and not settings.keep_steppers:
            try:
                stepper.path.unlink()
            except OSError:
                pass


def evaluate_candidate(base_raw: Mapping, values: Mapping, settings: _Settings, points: Optional[int] = None,
                       *, with_design: bool = False):
    """Evaluate one candidate (a top-level function: the task an executor runs): the paper's claims, then (when they
    hold) the toolbox's closed-loop claims (:func:`closed_loop_acceptance`), then (when accepted) the basin of
    :data:`TUNED_LAW` on ``settings.box`` (the user's original box; the candidate's own when None).

    Returns a :class:`Candidate` (and, with ``with_design``, also its Design and basin sweep).
    """
    start = time.perf_counter()
    values = dict(values)
    kc_factor = values.get("k_c") if settings.search_kc else None
    box_scale = math.prod(values.get(n, 1.0) for n in _BOX)
    points = settings.points if points is None else points
    design = basins = None
    raw = dict(base_raw)
    try:
        raw = apply_parameters(base_raw, {n: v for n, v in values.items() if n != "k_c"}, settings.q1_reference)
        if kc_factor is not None:
            raw["internal"]["k_c"] = "auto"
        design, raw = _design_of(raw, settings, kc_factor)
        claims = required_claims(design)
        beyond = beyond_paper_claims(design)
        failing = tuple(key for key, c in claims.items() if c.holds is not True and key not in beyond)
        spr = _finite(claims["section42.spr"].numbers.get("margin"))
        choice = None if design.internal_failure else design.internal.kc_choice
        tol = None if choice is None else choice.tolerable_error
        common = dict(values=values, raw=raw, spr_margin=spr, tolerable_error=tol, beyond_paper=bool(beyond),
                      margins=claim_margins(claims, choice))
        reason = f"{failing[0]}: {claims[failing[0]].reason}" if failing else ""
        closed = {}
        if not failing:
            closed = closed_loop_claims(design, claims)
            accepted, reason = closed_loop_acceptance(closed, bool(beyond))
            failing = () if accepted else ("closed_loop.verdict",)
        verdicts = {key: c.verdict_word for key, c in claims.items()} | (
            {"closed_loop.verdict": closed["closed_loop.verdict"].verdict_word} if closed else {})
        common.update(verdicts=verdicts, failing=failing,
                      closed_loop={key: c.verdict_word for key, c in closed.items()})
        if failing:
            cand = Candidate(feasible=False, score=1.0 + len(failing) / (len(claims) + 1), reason=reason, **common)
        else:
            basins = _basin(design, settings, points)
            swept = _basin_numbers(basins)
            cand = Candidate(feasible=True, score=_score(swept["converged"], swept["grid"], spr, tol, box_scale),
                             box_scale=box_scale, **swept, **common)
    except NmpnnError as exc:
        cand = Candidate(values=values, raw=raw, feasible=False, score=2.0, reason=str(exc), error=str(exc))
    except Exception as exc:  # a bug in one candidate must not end the search: recorded, counted, reported
        text = f"internal: {type(exc).__name__}: {exc}"
        cand = Candidate(values=values, raw=raw, feasible=False, score=2.0, reason=text, error=text)
    cand = replace(cand, seconds=time.perf_counter() - start)
    return (cand, design, basins) if with_design else cand


def _basin_numbers(basins) -> dict:
    """``{"converged", "grid", "area"}`` of a sweep of :data:`TUNED_LAW`: the converging grid points, the grid's size and
    the converged area (the converged fraction × the area of the box swept, the product of its axes' widths; the
    units of z1 × η1)."""
    outcome = basins.outcome[TUNED_LAW]
    converged, grid = int(np.sum(outcome == "converged")), int(outcome.size)
    columns = [basins.state_names.index(name) for name in basins.axes]
    area = math.prod(float(np.ptp(basins.initial_conditions[:, j])) for j in columns)
    return {"converged": converged, "grid": grid, "area": converged / grid * area}


def _evaluate_task(task):
    base_raw, values, settings = task
    return evaluate_candidate(base_raw, values, settings)


# -- the search --------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, repr=False)
class TuneResult(Brief):
    """What :func:`tune` found.

    Attributes
    ----------
    spec_name : str
    base_raw : dict
        The spec as given (a raw dict, as TOML reads it), from which the tuned spec is written.
    parameters : dict
        Name -> (lower, upper) searched.
    before : Candidate
        The spec as given, on the final grid (without the finishing stage: the search's first member, the
        spec's choices as far as the family expresses them).
    best : Candidate or None
        The best feasible candidate of the search (:attr:`Candidate.rank`), re-evaluated on the final grid
        and feasible there too (None: no candidate was feasible, or none stayed feasible when re-evaluated).
    history : tuple of Candidate
        Every evaluation of the search, in order.
    best_so_far : tuple of float
        After each evaluation, the best feasible converging fraction so far (nan before the first).
    stop : str
        Why the search ended: ``"budget"``, ``"time limit"``, ``"converged"`` (every member of the population
        scores the same: scipy's convergence test with ``tol = 0``; a positive tolerance would stop a
        population whose basins are all full before the SPR margin is improved), ``"interrupted"``, or
        ``"error: ..."`` (an executor failed, e.g. a worker died: the evaluations done are kept).
    finish_error : str or None
        Why the finishing stage stopped early (an interrupt or an error; what it had computed is kept).
    wall_time, search_time : float
        Seconds in total and in the search.
    certificate : dict or None
        The best design's full certificate.
    verification : VerificationReport or None
        Its re-verification.
    infeasibility : dict
        Claim key -> number of built candidates in which it did not hold (for "no candidate meets ...").
    unbuilt : int
        Candidates that could not be built (spec error, Section 3 impossible, internal error).
    tuned_raw : dict or None
        The tuned spec (raw dict) with name ``<name>_tuned``.
    figures : dict
        ``"before"`` / ``"after"`` / ``"refused"``: (BasinResult, Fig2Reproduction) of the final stage.
    refused : Candidate or None
        When no candidate was feasible and the closest one (:attr:`best_infeasible`) met every paper claim but the
        toolbox's closed-loop claims refused it: that candidate on the final grid, its basin on the spec's box swept
        (a design whose paper claims all hold, as v0.4.0's tune would have certified it; not certified, not written
        as the tuned spec).
    """

    spec_name: str
    parameters: dict
    before: Candidate
    best: Optional[Candidate]
    history: tuple
    best_so_far: tuple
    stop: str
    wall_time: float
    search_time: float
    certificate: Optional[dict] = None
    verification: object = None
    infeasibility: dict = field(default_factory=dict)
    tuned_raw: Optional[dict] = None
    figures: dict = field(default_factory=dict)
    base_raw: dict = field(default_factory=dict)
    unbuilt: int = 0
    finish_error: Optional[str] = None
    refused: Optional[Candidate] = None

    _key_numbers = ("evaluations", "evaluations_per_second")

    @property
    def evaluations(self) -> int:
        """Candidates evaluated (built or not)."""
        return len(self.history)

    @property
    def evaluations_per_second(self) -> float:
        """Evaluations per second of search time (NaN before any)."""
        return self.evaluations / self.search_time if self.search_time > 0 else float("nan")

    @property
    def certified(self) -> bool:
        """A feasible design was found, every required claim of its certificate holds and the certificate
        re-verifies."""
        if self.best is None or self.certificate is None or self.verification is None:
            return False
        return bool(self.best.feasible and certification(self.certificate["claims"]).certified
                    and self.verification.passed)

    @property
    def verified(self) -> bool:
        """A feasible design was found and its certificate re-verifies on its basis: :attr:`certified` for the
        paper's law; for a law beyond the paper (whose Theorems 2 and 3 cannot hold), every other required claim
        and the toolbox's closed-loop verdict hold in the certificate."""
        if self.best is None or not self.best.beyond_paper:
            return self.certified
        if self.certificate is None or self.verification is None or not self.verification.passed:
            return False
        excluded, holds = resting_on_the_paper_law(), {c["key"]: c["holds"] for c in self.certificate["claims"]}
        return bool(self.best.feasible and all(
            holds.get(d.key) is True for d in REGISTRY
            if (d.kind in CERTIFYING_KINDS and d.key not in excluded) or d.key == "closed_loop.verdict"))

    @property
    def never_held(self) -> tuple:
        """Required claims that held in no built candidate, hypotheses first (registry order)."""
        n = self.evaluations - self.unbuilt
        return tuple(key for key, count in self.infeasibility.items() if count == n and n > 0)

    @property
    def never_held_hypotheses(self) -> tuple:
        """The hypotheses of the paper's theorems that no candidate could meet."""
        return tuple(key for key in self.never_held if claim_kind(key) == "hypothesis")

    @property
    def best_infeasible(self) -> Optional[Candidate]:
        """The closest infeasible candidate (None when one is feasible or none was built): the fewest failing
        required claims, then the one whose first failing claim comes latest in the registry (it meets more of the
        earlier hypotheses), then the largest margin of that claim (:data:`CLAIM_MARGINS`), then the score."""
        if self.best is not None:
            return None
        built = [c for c in self.history if c.built and not c.feasible]
        if not built:
            return None

        order = {d.key: i for i, d in enumerate(REGISTRY)}

        def closeness(c):       # fewer failures; a first failure later in the registry; then that claim's margin
            first = c.failing[0] if c.failing else None
            return (-len(c.failing), order.get(first, len(order)),
                    c.margins.get(first, (None, -math.inf))[1], -c.score)
        return max(built, key=closeness)

    def closest(self) -> list:
        """How close the search came to each required claim that failed in some candidate: rows ``{"claim",
        "failed_in", "measure", "best_margin", "verdict", "at", "factor", "rho"}`` (most often failing first): the
        largest margin (:data:`CLAIM_MARGINS`) of the claim among the candidates in which it failed, its verdict
        there, the parameter values there, and the searched factor whose values move the margin most over every
        candidate that measured it so (the same measure; Spearman's ρ; None with fewer than 3 or no variation).  A
        failing claim with a positive margin meets its own measure and fails through a hypothesis (or is undecided:
        the measure is met but not proved)."""
        rows = []
        for key in sorted(self.infeasibility, key=lambda k: -self.infeasibility[k]):
            if not self.infeasibility[key]:
                continue
            measured = [c for c in self.history if key in c.margins]
            failed = [c for c in measured if key in c.failing]
            row = {"claim": key, "failed_in": self.infeasibility[key], "measure": None, "best_margin": None,
                   "verdict": None, "at": None, "factor": None, "rho": None}
            if failed:
                top = max(failed, key=lambda c: c.margins[key][1])
                measure = top.margins[key][0]
                row.update(measure=measure, best_margin=top.margins[key][1], verdict=top.verdicts.get(key),
                           at=dict(top.values))
                row.update(_strongest_factor([c for c in measured if c.margins[key][0] == measure], key,
                                             self.parameters))
            rows.append(row)
        return rows

    def infeasible_toml(self) -> str:
        """The closest infeasible candidate (:attr:`best_infeasible`) as TOML, marked NOT CERTIFIED in its name and
        header with its failing claims and how close the search came (InputError when a design was found or none
        was built)."""
        from .model.spec import spec_to_toml

        cand = self.best_infeasible
        if cand is None:
            raise InputError("a feasible design was found, or no candidate was built: no infeasible spec to write",
                             "infeasible")
        raw = copy.deepcopy(cand.raw)
        raw["name"] = f"{self.spec_name}_infeasible"
        raw["description"] = "NOT CERTIFIED: the closest infeasible candidate of nmpnn-design tune"
        header = [f"{raw['name']}: NOT CERTIFIED -- no feasible design was found; this is the closest candidate of",
                  f"`nmpnn-design tune` from {self.spec_name!r} ({self.evaluations} evaluations, stopped: {self.stop}).",
                  f"Failing claims: {', '.join(cand.failing)}."]
        for key in cand.failing:
            if key in cand.margins:
                header.append(f"  {key}: {cand.margins[key][0]} = {cand.margins[key][1]:.4g}")
        header.append(_CLOSEST_HEADING[0].upper() + _CLOSEST_HEADING[1:])
        header += ["  " + _closest_text(row) for row in self.closest()]
        return spec_to_toml(raw, header=tuple(header))

    def write_infeasible_spec(self, path: PathLike) -> Path:
        """Write :meth:`infeasible_toml` to ``path`` atomically; returns the path.

        Parameters
        ----------
        path : str or Path
            The file, e.g. ``TUNED.infeasible.toml`` beside the tuned spec's name.
        """
        return write_text(path, self.infeasible_toml())

    def _headline(self) -> str:
        if self.best is None:
            return f"{self.spec_name}: no feasible design ({self.stop})"
        return (f"{self.spec_name}: converged {_fraction(self.before)} → {_fraction(self.best)} of the spec's box "
                f"({self.stop})")

    def changes(self) -> list:
        """``(section.key, before, after)`` for every value the tuned spec changes."""
        if self.tuned_raw is None:
            return []
        out = []
        for section, table in self.tuned_raw.items():
            if not isinstance(table, dict):
                continue
            for key, value in table.items():
                old = self.base_raw.get(section, {}).get(key, "(default)")
                if value != old and not isinstance(value, dict):
                    out.append((f"{section}.{key}", old, value))
        return out

    def summary(self) -> str:
        """What the search found, in words: the best candidate, the claims no candidate met and what to change."""
        lines = [f"tune {self.spec_name}: {self.evaluations} evaluations in {self.search_time:.1f} s of search "
                 f"({self.evaluations_per_second:.2f} /s; {self.wall_time:.1f} s in all), stopped: {self.stop}",
                 f"  searched: {', '.join(self.parameters)}",
                 f"  before: {_describe(self.before)}"]
        if self.best is None:
            lines.append("  no feasible candidate: every candidate failed a required claim")
            if self.never_held:
                hyp = self.never_held_hypotheses
                rest = [k for k in self.never_held if k not in hyp]
                lines.append(f"  no candidate meets the hypothesis: {', '.join(hyp)}" + (
                    f" (nor, hence, {', '.join(rest)})" if rest else "") if hyp else
                             f"  no candidate meets: {', '.join(rest)}")
                if set(hyp) & _BOX_DEPENDENT and not any(n in self.parameters for n in _BOX):
                    lines.append("  the operating box was kept: allow_box / --allow-box lets the search shrink it")
                if "assumption3.contraction" in hyp:
                    lines.append("  (23) is a condition on the model b̂ ([model] bhat) against b over the box: tune does "
                                 "not search b̂, a better model (or a smaller box) is the user's change")
            worst = sorted(self.infeasibility.items(), key=lambda kv: -kv[1])
            lines.append("  failing claims (candidates): " + ", ".join(f"{k} ({v})" for k, v in worst if v))
            lines.append(f"  {_CLOSEST_HEADING}")
            lines += ["    " + _closest_text(row) for row in self.closest()]
            if self.refused is not None:
                lines.append(f"  closest, refused by the closed-loop claims: {_describe(self.refused)}")
        else:
            lines.append(f"  after:  {_describe(self.best)}")
            for where, old, new in self.changes():
                lines.append(f"    {where}: {old} → {new}")
            if not self.changes():
                lines.append(f"    no change: {_KEPT}")
            if self.verification is not None:
                lines.append("  certificate: " + ("re-verified" if self.verification.passed else "VERIFICATION FAILED"))
        if self.unbuilt:
            first = next(c for c in self.history if not c.built)
            lines.append(f"  {self.unbuilt} candidate(s) could not be built (first: {first.reason[:160]})")
        if self.finish_error:
            lines.append(f"  the finishing stage stopped early: {self.finish_error}")
        errors = sum(1 for c in self.history if c.error and c.error.startswith("internal:"))
        if errors:
            lines.append(f"  {errors} candidate(s) raised an internal error (first: "
                         f"{next(c.error for c in self.history if c.error and c.error.startswith('internal:'))})")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The result as plain JSON (the tune record)."""
        return {"spec": self.spec_name, "parameters": {k: list(v) for k, v in self.parameters.items()},
                "stop": self.stop, "evaluations": self.evaluations, "search_time": self.search_time,
                "wall_time": self.wall_time, "evaluations_per_second": self.evaluations_per_second,
                "before": self.before.to_dict(), "best": None if self.best is None else self.best.to_dict(),
                "best_so_far": [None if math.isnan(x) else x for x in self.best_so_far],
                "infeasibility": self.infeasibility, "unbuilt": self.unbuilt, "finish_error": self.finish_error,
                "never_held": list(self.never_held),
                "never_held_hypotheses": list(self.never_held_hypotheses),
                "closest": self.closest(),
                "refused": None if self.refused is None else self.refused.to_dict(),
                "certified": self.certified, "verified": self.verified,
                "changes": [list(c) for c in self.changes()]}

    def tuned_toml(self) -> str:
        """The tuned spec as TOML, its header saying what changed and why (InputError when none was found)."""
        from .model.spec import spec_to_toml

        if self.tuned_raw is None:
            raise InputError("no feasible design was found: nothing to write", "tuned")
        header = [f"{self.tuned_raw['name']}: written by `nmpnn-design tune` from {self.spec_name!r}.",
                  f"Objective ({TUNED_LAW} converging on the {self.best.grid}-point grid of (z1, the first internal "
                  "state) over the spec's",
                  "operating box, then the certified box's size, the SPR margin, the tolerable |e|), every hypothesis "
                  "and conclusion",
                  "claim holding and the toolbox's closed-loop verdict accepted" + (
                      " -- beyond the paper: the adaptive law is not (47), Theorems 2 and 3 are not concluded, the "
                      "closed-loop verdict holds" if self.best.beyond_paper and self.verified else
                      "" if self.certified else " -- NOT CERTIFIED: see the certificate") + ":",
                  f"  before: {_describe(self.before)}",
                  f"  after:  {_describe(self.best)}",
                  f"Search: differential evolution, {self.evaluations} evaluations, stopped: {self.stop}.",
                  "Changed (tuned factor on the original choice):"]
        comments = {}
        for where, old, new in self.changes():
            why = _why(where, self.best.values)
            header.append(f"  {where}: {old} -> {new}" + (f"  ({why})" if why else ""))
            comments[where] = f"tuned, was {old}"
        if not self.changes():
            header.append(f"  nothing: {_KEPT}")
        return spec_to_toml(self.tuned_raw, header=tuple(header), comments=comments)

    def write_spec(self, path: PathLike) -> Path:
        """Write :meth:`tuned_toml` to ``path`` atomically; returns the path.

        Parameters
        ----------
        path : str or Path
            The tuned spec's file.
        """
        return write_text(path, self.tuned_toml())

    def plot(self, path: Optional[PathLike] = None) -> Plot:
        """Before/after figure: the basin of u_L + u_ad − u_R and Fig. 2 of the spec as given and of the tuned
        design (a :class:`~nmpnn_design.core.figure.Plot`).

        Parameters
        ----------
        path : str or Path, optional
            Also save the figure there.
        """
        import matplotlib.pyplot as plt

        from .closed_loop.plots import plot_basins, plot_fig2
        from .core.figure import Plot

        if not self.figures:
            raise InputError("nothing was simulated (no finishing stage, or the spec cannot be built)", "tuned")
        missing = {"before": "the spec as given could not be simulated", "after": "no feasible design was found"}
        shown = [label for label in ("before", "after", "refused") if label in self.figures]
        notes = tuple(f"{label}: {missing[label]}" for label in ("before", "after") if label not in self.figures)
        fig = plt.figure(figsize=(6.5 * len(shown) + 0.5, 11), layout="constrained")   # no blank half
        top, bottom = fig.subfigures(2, 1, height_ratios=(1, 1.6))
        panels, artists = [], {}
        for sub_b, sub_f, label in zip(np.ravel(top.subfigures(1, len(shown), squeeze=False)),
                                       np.ravel(bottom.subfigures(1, len(shown), squeeze=False)), shown):
            basins, fig2 = self.figures[label]
            cand = {"before": self.before, "after": self.best, "refused": self.refused}[label]
            panels += list(plot_basins(basins, fig=sub_b, title=f"{label}: {_fraction(cand)} converge").axes)
            panels += list(plot_fig2(fig2.results, fig=sub_f,
                                     title=f"{label}: Fig. 2 from x0 = {_format.point(fig2.x0, 3)}").axes)
        fig.suptitle(f"tune {self.spec_name}: {self.evaluations} evaluations, {self.stop}"
                     + "".join(f"\n{note}" for note in notes))
        plot = Plot(figure=fig, axes=tuple(panels), artists=artists, notes=notes)
        if path is not None:
            plot.savefig(path, dpi=110)
        return plot


#: Hypotheses decided on the operating box (shrinking it can make them hold).
_BOX_DEPENDENT = {"assumption2.input_sign", "assumption3.contraction", "assumption1.sector", "model.finite"}


def claim_kind(key: str) -> str:
    """The kind of a registry claim (``hypothesis``, ``conclusion`` ...)."""
    from .claims.registry import by_key

    return by_key()[key].kind


def _fraction(c: Optional[Candidate]) -> str:
    if c is None or not c.grid:
        return "— (infeasible)" if c is not None else "—"
    return f"{c.converged}/{c.grid} ({c.fraction:.0%})"


def _describe(c: Candidate) -> str:
    if not c.feasible and not c.grid:
        return f"infeasible: {c.reason[:160]}"
    text = f"{TUNED_LAW} converges from {_fraction(c)} of the spec's box"
    if c.area is not None:
        text += f" (area {c.area:.4g} in z1 × η1)"
    if c.spr_margin is not None:
        text += f", SPR margin {c.spr_margin:.4g}"
    if c.tolerable_error is not None:
        text += f", tolerable |e| {c.tolerable_error:.4g}"
    if c.closed_loop:
        text += "; closed loop " + " / ".join(f"{key.split('.')[-1]} {word}" for key, word in c.closed_loop.items())
    if c.beyond_paper:
        text += "; law beyond the paper (Theorems 2, 3 not required)"
    if not c.feasible:
        text += f"; fails: {', '.join(c.failing) or c.error}"
    return text


def _strongest_factor(candidates, key: str, parameters) -> dict:
    """``{"factor", "rho"}``: the searched parameter whose values correlate most with the margin of ``key`` over
    ``candidates`` (Spearman's ρ, the Pearson correlation of the ranks; None with fewer than 3 candidates or no
    variation)."""
    from scipy.stats import rankdata  # ties share their average rank

    margins = [c.margins[key][1] for c in candidates]
    best = {"factor": None, "rho": None}
    if len(candidates) < 3 or np.ptp(margins) == 0:
        return best
    for name in parameters:
        values = [c.values.get(name, math.nan) for c in candidates]
        if not all(math.isfinite(v) for v in values) or np.ptp(values) == 0:
            continue
        rho = float(np.corrcoef(rankdata(values), rankdata(margins))[0, 1])
        if math.isfinite(rho) and (best["rho"] is None or abs(rho) > abs(best["rho"])):
            best = {"factor": name, "rho": rho}
    return best


#: The heading of :meth:`TuneResult.closest`'s lines (the summary's and the infeasible spec's).
_CLOSEST_HEADING = ("how close the search came (the largest margin among the candidates a claim failed in; the factor "
                    "that moves it most):")
#: What the summary and the tuned spec say when the search changed nothing.
_KEPT = "no candidate beat the spec as given, whose design is kept"


def _closest_text(row: dict) -> str:
    """One line of :meth:`TuneResult.closest`."""
    text = f"{row['claim']} (failed in {row['failed_in']}): "
    if row["best_margin"] is None:
        return text + "no scalar measure"
    text += f"best {row['measure']} = {row['best_margin']:.4g}"
    if row["best_margin"] > 0:
        text += (" (> 0, but not proved: undecided)" if row["verdict"] == "undecided" else
                 " (> 0: this measure is met; the claim fails through a hypothesis)")
    if row["factor"] is not None:
        text += (f"; moved most by {row['factor']} (Spearman ρ = {row['rho']:+.2f}: "
                 f"{'larger' if row['rho'] > 0 else 'smaller'} values raise it)")
    return text


def _why(where: str, values: Mapping) -> str:
    """The tuned factor(s) behind a changed spec entry (:attr:`Parameter.touches`)."""
    def touches(entry):
        return where == entry or (entry.endswith("*") and where.startswith(entry[:-1]))
    names = [n for n in values if any(touches(entry) for entry in PARAMETERS[n].touches)]
    return ", ".join(f"{n} = {values[n]:.4g}" + (" × auto" if n == "k_c" else "") for n in names)


#: Default wall-clock seconds of :func:`tune`'s search (its ``time``): with the finishing stage, ``tune SPEC`` stays
#: under 3 minutes on 2 cores on every library plant (measured: ``benchmarks/bench_tune.py --library``).
DEFAULT_TIME = 90.0


class _Search:
    """The state of one search: the archive of evaluations, the best so far, the budget and the progress."""

    def __init__(self, base_raw, names, bounds, settings, executor, budget, seconds, progress):
        self.base_raw, self.names, self.bounds, self.settings = base_raw, names, bounds, settings
        self.executor, self.budget, self.seconds = executor, budget, seconds
        self.history, self.best_so_far, self.best = [], [], None
        self.start = time.perf_counter()
        self.stop = None
        self.reporter = Reporter(progress, unit="design")

    def values(self, x) -> dict:
        return {n: PARAMETERS[n].from_unit(float(xi), *self.bounds[n]) for n, xi in zip(self.names, x)}

    def out_of_time(self) -> bool:
        return self.seconds is not None and time.perf_counter() - self.start > self.seconds

    def map(self, func, population):
        """The ``workers`` hook of differential_evolution: evaluate a generation on the executor and record it
        (``func``, scipy's wrapper of the objective, is not needed: the archive is kept here)."""
        population = list(population)
        room = self.budget - len(self.history)
        if room <= 0 or (self.history and self.out_of_time()):    # the first generation always runs
            self.stop = self.stop or ("budget" if room <= 0 else "time limit")
            return [3.0] * len(population)              # never evaluated; the callback stops the search next
        tasks = [(self.base_raw, self.values(x), self.settings) for x in population[:room]]
        if self.executor is None:
            scores = []
            for task in tasks:
                if self.history and self.out_of_time():       # the time is up within the generation: stop here
                    self.stop = self.stop or "time limit"
                    break
                self.record(_evaluate_task(task))
                interrupt.check()            # a Ctrl-C a library swallowed inside the evaluation stops the search
                scores.append(self.history[-1].score)
            return scores + [3.0] * (len(population) - len(scores))
        futures = [self.executor.submit(_evaluate_task, task) for task in tasks]
        done = {}
        try:
            for fut in as_completed(futures):
                if fut.cancelled():
                    continue
                done[fut] = fut.result()
                interrupt.check()
                self.show(len(self.history) + len(done))
                if self.out_of_time():      # the evaluations not started are cancelled, the running ones finish
                    self.stop = self.stop or "time limit"
                    for other in futures:
                        other.cancel()
        finally:   # what finished is kept (in the population's order, as in this process), the rest cancelled
            for fut in futures:
                if fut in done:
                    self.record(done[fut], show=False)
                else:
                    fut.cancel()
        self.show(len(self.history))      # the best of the generation, now that it is recorded
        return [done[fut].score if fut in done else 3.0 for fut in futures] + [3.0] * (len(population) - len(futures))

    def record(self, cand: Candidate, show: bool = True):
        self.history.append(cand)
        if cand.feasible and (self.best is None or cand.rank > self.best.rank):
            self.best = cand
        self.best_so_far.append(self.best.fraction if self.best else float("nan"))
        if show:
            self.show(len(self.history))

    def show(self, done: int):
        """Tell ``progress`` (the one protocol, :mod:`nmpnn_design.core.progress`) the evaluations done and the best
        feasible fraction so far: ``("tune: best feasible …", done, budget)``."""
        self.reporter("tune: best feasible " + ("none yet" if self.best is None else _fraction(self.best)), done,
                      self.budget)

    def callback(self, intermediate_result=None) -> bool:
        if len(self.history) >= self.budget:
            self.stop = self.stop or "budget"
        elif self.out_of_time():
            self.stop = self.stop or "time limit"
        return self.stop is not None


def tune(spec: Union[DesignSpec, Design, Mapping, PathLike], *,
         parameters: Optional[Union[Sequence[str], Mapping]] = None, allow_box: bool = False, robust: bool = False,
         budget: int = 64, population: Optional[int] = None, time: Optional[float] = DEFAULT_TIME,
         points: int = 8, final_points: int = 20, t_final: Optional[float] = None,
         executor: Optional[Executor] = None, workers: Optional[int] = None, seed: int = 0,
         proof_boxes: Optional[int] = None, keep_steppers: bool = False, finish: bool = True,
         progress: Progress = None) -> TuneResult:
    """Search the design family (:data:`PARAMETERS`) for the best certified design of ``spec``.

    Parameters
    ----------
    spec : DesignSpec, str or Path
        A spec, an example name or a TOML path (module docstring for everything below).
    parameters : sequence of names or mapping name -> (lower, upper), optional
        What to search (default: every parameter that applies, :func:`tunable_parameters`) and its range
        (default: :data:`PARAMETERS`).
    allow_box : bool
        Also shrink the operating box (z1 and η ranges) where the candidate's claims are proved; its basin is still
        swept on the spec's box.
    robust : bool
        Also search the adaptive law (``robust_law``: (47), σ- or e-modification, and ``robust_constant``), beyond the
        paper: such a candidate is feasible on the toolbox's own closed-loop verdict (docs/robust-adaptation.md).
    budget : int
        Evaluations of the search (the base point included).
    population : int, optional
        Population of differential evolution (≥ 5; default max(8, number of parameters) capped by the budget).
    time : float or None
        Wall-clock seconds of the search (default :data:`DEFAULT_TIME`; None: the ``budget`` alone): once spent, no
        evaluation starts, those running finish, and the best candidate so far is finished (before/after,
        certificate, verification, Fig. 2) and returned.  The default keeps ``tune SPEC`` under 3 minutes on 2
        cores on every library plant (``benchmarks/bench_tune.py --library``).
    points, final_points : int
        Grid points per axis during the search and in the final comparison.
    t_final : float, optional
        Horizon of the basin runs (default the spec's ``simulation.t_final``).
    executor : Executor, optional
        Where the evaluations run (any ``concurrent.futures.Executor``, e.g. Dask's ``client.get_executor()``);
        used as given and not shut down.  Default: a process pool of ``workers`` processes (default the CPUs);
        ``workers=1`` evaluates in this process.
    workers : int, optional
        The size of that default pool.
    seed : int
        Seed of the initial population and of the evolution.
    proof_boxes : int, optional
        Budget of each branch-and-bound proof of a candidate, in box evaluations (default
        :data:`~nmpnn_design.proofs.prover.PROOF_BOXES`).  The tuned design's certificate is always built with the
        default, the budget ``verify`` re-runs an undecided claim's search with.
    keep_steppers : bool
        Keep the compiled steppers of the candidates in the private cache (default: remove those of candidates that
        lost, so that a search does not fill the cache).
    finish : bool
        Run the finishing stage (before/after on the final grid, certificate, verify, Fig. 2).
    progress : None, bool or callable
        True: a tqdm bar showing the best feasible fraction so far; a callable is told
        ``progress("tune: best feasible …", evaluations done, budget)`` (:mod:`nmpnn_design.core.progress`).

    Returns
    -------
    TuneResult
        Also after a ``KeyboardInterrupt`` or an executor's failure during the search (``stop``), or during the
        finishing stage (``finish_error``): what was computed is kept.
    """
    from .closed_loop.basins import operating_ranges
    from .closed_loop.simulate import _cpus

    base = _resolve_base(spec)
    base_raw = copy.deepcopy(base.raw)
    bounds = _bounds(parameters, base_raw, allow_box, robust)
    budget, points, final_points, seconds, t_final, proof_boxes, workers = _checked_arguments(
        budget, points, final_points, time, t_final, proof_boxes, workers, executor, population)
    n_workers = workers or _cpus()
    own = executor is None and n_workers > 1
    start = perf_counter()
    q1_reference, bounds = _q1_reference(base, bounds, proof_boxes)
    names = tuple(bounds)
    settings = _Settings(points=points, t_final=t_final, proof_boxes=proof_boxes,
                         threads=1 if (own or executor is not None) else None, keep_steppers=keep_steppers,
                         search_kc="k_c" in names, q1_reference=q1_reference, box=operating_ranges(base))
    population = _population_size(population, names, budget)
    pool = ProcessPoolExecutor(max_workers=n_workers) if own else executor
    search = _Search(base_raw, names, bounds, settings, pool, budget, seconds, progress)
    _run_search(search, population, seed, own)
    search_time = perf_counter() - start
    result = _search_result(base, search, search_time)
    if finish:
        result = _finish(result, base, settings, final_points)
    return replace(result, wall_time=perf_counter() - start)


def _resolve_base(spec):
    """The DesignSpec behind ``spec`` (a spec, a Design, an example name or a TOML path)."""
    from .design import Design
    from .model.examples import resolve_spec
    from .model.spec import DesignSpec

    base = spec.spec if isinstance(spec, Design) else (resolve_spec(str(spec)) if isinstance(spec, (str, os.PathLike))
                                                       else spec)
    if not isinstance(base, DesignSpec):
        raise InputError(f"must be a DesignSpec, a Design, an example name or a spec path, got {type(spec).__name__}",
                         "spec")
    return base


def _checked_arguments(budget, points, final_points, seconds, t_final, proof_boxes, workers, executor,
                       population) -> tuple:
    """The budgets and sizes of :func:`tune` checked, in its parameters' order: ``(budget, points, final_points,
    seconds, t_final, proof_boxes, workers)`` normalised (``executor`` and ``population`` are only checked)."""
    budget = positive_integer(budget, "budget")
    points, final_points = (positive_integer(p, name) for p, name in ((points, "points"),
                                                                      (final_points, "final_points")))
    if points < 2 or final_points < 2:
        raise InputError("a grid needs at least 2 points per axis", "points" if points < 2 else "final_points")
    if seconds is not None:
        seconds = positive_number(seconds, "time")
    if t_final is not None:
        t_final = positive_number(t_final, "t_final")
    proof_boxes = None if proof_boxes is None else positive_integer(proof_boxes, "proof_boxes")
    if workers is not None:
        workers = positive_integer(workers, "workers")
    if executor is not None and not isinstance(executor, Executor):
        raise InputError(f"must be a concurrent.futures.Executor, got {type(executor).__name__}", "executor")
    if population is not None and positive_integer(population, "population") < MIN_POPULATION:
        raise InputError(f"differential evolution needs a population of at least {MIN_POPULATION}, got {population}",
                         "population")
    return budget, points, final_points, seconds, t_final, proof_boxes, workers


def _q1_reference(base, bounds: dict, proof_boxes) -> tuple:
    """``(q1_reference, bounds)``: the reference of the Q1 factor, the Q1 the LMI chose for the spec (None when
    Q1 is not searched or the spec gives its own), and the bounds, without Q1 when that LMI failed."""
    from .design import Design

    if "Q1" not in bounds or base.internal.Q1 is not None:
        return None, bounds
    reference = Design(base, proof_boxes=proof_boxes, memo=_DESIGN_MEMO)
    if reference.internal_failure is not None:
        return None, {n: b for n, b in bounds.items() if n != "Q1"}
    return tuple(map(tuple, np.atleast_2d(reference.internal.Q1).tolist())), bounds


def _population_size(population, names: tuple, budget: int):
    """The population of differential evolution: as given, or max(8, number of parameters) capped by the budget
    (a cap of at least :data:`MIN_POPULATION`); 1 when there is nothing to search."""
    if not names:
        return 1
    return min(max(8, len(names)), max(MIN_POPULATION, budget)) if population is None else population


def _run_search(search: _Search, population, seed: int, own: bool) -> None:
    """Run the search, recording why it stopped in ``search.stop`` (also after an interrupt or an executor's
    failure); shut down the pool if it is our own and close the progress bar."""
    try:
        _evolve(search, population, seed)
    except KeyboardInterrupt:
        search.stop = "interrupted"
        interrupt.acknowledge()             # handled on purpose: the best design is finished and written
    except Exception as exc:   # an executor failed (a worker died, a lost Dask worker): keep what was evaluated
        search.stop = f"error: {type(exc).__name__}: {exc}"
    finally:
        if own:
            search.executor.shutdown(wait=search.stop != "interrupted", cancel_futures=True)
        search.reporter.close()


def _evolve(search: _Search, population, seed: int) -> None:
    """Differential evolution over the unit cube of ``search.names``, from a Latin hypercube whose first point is
    the spec's own choice; with nothing to search, only the spec itself is evaluated."""
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    names, budget = search.names, search.budget
    if not names:
        search.map(None, [[]])
        search.stop = "nothing to search"
        return
    base_point = [_base_unit(n, search.base_raw, search.bounds[n]) for n in names]
    init = qmc.LatinHypercube(d=len(names), seed=seed).random(population)
    init[0] = base_point
    maxiter = max(0, math.ceil(budget / population) - 1)
    res = differential_evolution(lambda x: 3.0, [(0.0, 1.0)] * len(names), init=init, maxiter=maxiter,
                                 workers=search.map, updating="deferred", polish=False, rng=seed,
                                 callback=search.callback, tol=0.0)
    search.stop = search.stop or ("converged" if res.success and len(search.history) < budget
                                  else "budget")  # converged: the whole population scores the same


def _search_result(base, search: _Search, search_time: float) -> TuneResult:
    """The TuneResult of the search alone (before: the spec as given, the first evaluation of the search)."""
    return TuneResult(spec_name=base.name, parameters=search.bounds, before=search.history[0] if search.history else
                      evaluate_candidate(search.base_raw, {}, replace(search.settings, search_kc=False)),
                      best=search.best, history=tuple(search.history), best_so_far=tuple(search.best_so_far),
                      stop=search.stop, wall_time=search_time, search_time=search_time,
                      infeasibility=_infeasibility(search.history), base_raw=search.base_raw,
                      unbuilt=sum(not c.built for c in search.history))


def _bounds(parameters, base_raw, allow_box, robust) -> dict:
    applicable = tunable_parameters(base_raw, allow_box=allow_box, robust=robust)
    if parameters is None:
        return {n: (PARAMETERS[n].lower, PARAMETERS[n].upper) for n in applicable}
    items = parameters.items() if isinstance(parameters, Mapping) else ((n, None) for n in parameters)
    out = {}
    for name, rng in items:
        if name not in PARAMETERS:
            raise InputError(f"unknown tunable parameter {name!r} (known: {', '.join(PARAMETERS)})", "parameters")
        if name not in applicable:
            why = ("needs allow_box" if name in _BOX else "needs robust" if name == "robust_law" else
                   "changes nothing for this spec")
            raise InputError(f"{name!r} {why}", "parameters")
        p = PARAMETERS[name]
        out[name] = check_range(name, *((p.lower, p.upper) if rng is None else (float(rng[0]), float(rng[1]))))
    return out


def _base_unit(name: str, raw: Mapping, bounds: tuple) -> float:
    """The spec's own choice in the unit cube: factor 1 (k_c: the "auto" value, also for a numeric k_c); the
    leak at D_L's present smallest root, clamped to the leak's range (an integrator gets the lower end); the spec's
    own adaptive law (the middle of its share of ``robust_law``'s interval)."""
    p = PARAMETERS[name]
    if name == "robust_law":
        choices = robust_choices(raw)
        own = choices.index(raw.get("nn", {}).get("robust", "none"))
        return p.to_unit((own + 0.5) / len(choices), *bounds)
    if name == "leak":
        roots, i = _smallest_real_root(raw["error_dynamics"]["D_L"])
        return p.to_unit(max(float(-roots[i].real), bounds[0]), *bounds)
    return p.to_unit(1.0, *bounds)


def _infeasibility(history) -> dict:
    """Claim key -> built candidates in which the claim did not hold (as feasibility requires: not the claims a law
    beyond the paper cannot meet; ``closed_loop.verdict`` when refused by :func:`closed_loop_acceptance`)."""
    counts: dict = {}
    for cand in history:
        for key in cand.verdicts:
            counts[key] = counts.get(key, 0) + (key in cand.failing)
    return counts


#: Feasible candidates of the search re-evaluated, best first, until one is feasible on the final grid too (a
#: proof with a time budget may come out undecided under another load).
_FINAL_TRIES = 3


def _finish(result: TuneResult, base, settings: _Settings, final_points: int) -> TuneResult:
    """Before and after on the final grid, the tuned design's certificate and its re-verification, Fig. 2; an
    interrupt or an error stops it with what it had (``finish_error``)."""
    final = replace(settings, keep_steppers=True, threads=None, search_kc=False)
    out = result
    try:
        out = _finish_before(out, final, final_points)
        out = (_finish_after(out, base, final, final_points) if result.best is not None else
               _finish_refused(out, final, final_points))
    except KeyboardInterrupt:
        interrupt.acknowledge()
        return replace(out, finish_error="interrupted")
    except Exception as exc:
        return replace(out, finish_error=f"{type(exc).__name__}: {exc}")
    return out


def _evaluated_and_swept(raw: Mapping, final: _Settings, points: int) -> tuple:
    """``(candidate, design, basins)`` of a spec on the final grid, its basin swept also when it is infeasible (the
    spec as given, the closest refused candidate: their basins are still shown); basins None when it cannot be
    built."""
    cand, design, basins = evaluate_candidate(raw, {}, final, points, with_design=True)
    if basins is None and design is not None and design.internal_failure is None:
        basins = _basin(design, final, points)
        cand = replace(cand, **_basin_numbers(basins))
    return cand, design, basins


def _finish_before(result: TuneResult, final: _Settings, points: int) -> TuneResult:
    before, design, basins = _evaluated_and_swept(result.base_raw, final, points)
    figures = dict(result.figures)
    if basins is not None:
        figures["before"] = (basins, design.fig2())
    return replace(result, before=before, figures=figures)


def _finish_refused(result: TuneResult, final: _Settings, points: int) -> TuneResult:
    """No feasible design, and the closest candidate met every paper claim but the toolbox's closed-loop claims
    refused it: its basin on the spec's box, for the before/after (``refused``, ``figures["refused"]``)."""
    closest = result.best_infeasible
    if closest is None or closest.failing != ("closed_loop.verdict",):
        return result
    refused, design, basins = _evaluated_and_swept(closest.raw, final, points)
    refused = replace(refused, values=closest.values, box_scale=closest.box_scale)
    return replace(result, refused=refused, figures=dict(result.figures) | {"refused": (basins, design.fig2())})


def _finish_after(result: TuneResult, base, final: _Settings, points: int) -> TuneResult:
    from .claims.verify import verify_certificate
    from .design import Design
    from .model.spec import load_spec

    ranked = sorted((c for c in result.history if c.feasible), key=lambda c: c.rank, reverse=True)
    for cand in ranked[:_FINAL_TRIES]:
        best, _, basins = evaluate_candidate(cand.raw, {}, final, points, with_design=True)
        if best.feasible:
            break
    else:
        return replace(result, best=None, finish_error=(
            f"none of the best {min(len(ranked), _FINAL_TRIES)} feasible candidates stayed feasible when "
            f"re-evaluated (last: {best.reason[:200]})"))
    best = replace(best, values=cand.values, box_scale=cand.box_scale)
    tuned_raw = copy.deepcopy(best.raw)
    tuned_raw["name"] = f"{base.name}_tuned"
    tuned_raw["description"] = (f"{base.description} -- tuned by nmpnn-design tune" if base.description
                                else "tuned by nmpnn-design tune")
    design = Design(load_spec(tuned_raw), memo=_DESIGN_MEMO)      # the default proof budget: what verify re-runs
    certificate = design.certificate()
    out = replace(result, best=best, tuned_raw=tuned_raw, certificate=certificate,
                  verification=verify_certificate(certificate))
    return replace(out, figures=dict(out.figures) | {"after": (basins, design.fig2())})
