"""The closed loop: Theorem 3 (the paper's conclusion) and what the toolbox establishes itself.

* :class:`SmallGain` — Theorem 3: the small-gain condition (56) for the interconnection of Σ_η and
  the error dynamics, from the ISPS constants (12) and the KYP bound (49);
* :class:`LocalStabilityClaim` — the toolbox's own verdict (kind ``established``): the sampled-data loop
  linearised at its equilibrium (docs/local-stability.md);
* :class:`LongRuns` — simulation evidence (kind ``evidence``): the paper's controller run from the origin, x0,
  every corner and face centre of the certified region and seeded interior points, each over five time constants
  of the slowest transverse mode, classified by rate (issue 29);
* :class:`ClosedLoopVerdict` — the two together, set against Theorem 3: "the paper's theorem is
  contradicted on this plant" when Theorem 3 holds and a run's plant diverges.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from ..closed_loop.local_stability import DECIDING_NUMBERS, INVARIANCE_LIMIT, MISMATCH_LIMIT, RESIDUAL_LIMIT, decide
from ..closed_loop.long_run import (
    CLEAR_BAND_FACTOR,
    EVENTS,
    EVIDENCE_INTERIOR,
    INPUT_SPIKE,
    LONG_HORIZON_MAX,
    LONG_RUN_CLASSES,
    events_mask,
    evidence_guard,
    evidence_points,
    long_horizon,
    long_run_evidence,
    long_run_reason,
    long_run_verdict,
    mask_classes,
    mask_events,
)
from ..closed_loop.manifold import POINT_BAND
from ..closed_loop.options import SimulationOptions
from ..closed_loop.smallgain import error_dynamics_bound, small_gain_condition
from ..core.jsonable import to_jsonable
from .base import ClaimDef, Mismatch, Number, same_array, same_witness
from .theorem1 import ISPS, KcAdmissible
from .theorem2 import KYP, ErrorDynamicsStructure, Theorem2

__all__ = ["ANALYSED_RUNS", "PAPER_LAW", "ClosedLoopVerdict", "LocalStabilityClaim", "LongRuns", "SmallGain",
           "STABILITY_OPTIONS", "certified_region", "closed_loop_runs", "equilibrium_state", "evidence_options",
           "evidence_runs", "rebuilt_controller", "long_runs_of", "rebuilt_simulator", "stability_of"]

#: The control law of the paper's Theorem 3 (linear + adaptive NN + robustifying term).
PAPER_LAW = "L+ad-R"
#: Integrator tolerances of the local-stability analysis: sensitivities sharper than a simulation's (no wall clock
#: either).
STABILITY_OPTIONS = SimulationOptions(rtol=1e-10, atol=1e-12, wall_time=None)
#: The seed of the evidence's interior points.
EVIDENCE_SEED = 0
#: Runs whose settling point is analysed when they converge (Newton on the manifold and its transverse spectrum,
#: 0.3–1 s each): x0 and the first interior points, this many in all.
ANALYSED_RUNS = 3
#: The shortest horizon the size estimate prices a closed-loop run in (s): runs of this length per run of the claims.
_PRICED_HORIZON = 20.0

#: The constants of (54)–(56), in the order of :class:`~nmpnn_design.closed_loop.smallgain.SmallGainResult`.
#: The constants of (54)–(56), in the order of :class:`~nmpnn_design.closed_loop.smallgain.SmallGainResult`.
_CONSTANTS = ("k11", "gamma11", "gamma12", "k21", "gamma21", "ratio", "eps1", "eps2", "lhs")


class SmallGain(ClaimDef):
    """Theorem 3's conclusion: (56) holds for the constants of Σ_η (ISPS) and of the error
    dynamics (49), so the interconnection is ISPS (uniformly ultimately bounded)."""

    key = "theorem3.small_gain"
    title = "Theorem 3: small gain (56)"
    kind = "conclusion"
    hypotheses = (ISPS.key, Theorem2.key)
    numbers = tuple(Number(name, optional=True) for name in _CONSTANTS)
    reads = ("section42.error_dynamics", "section42.kyp")
    method = "numeric (closed form from the stored ISPS and KYP constants)"

    def compute(self, design):
        if design.internal_failure is not None:
            return self.make(holds=None, method="numeric",
                             reason=f"cannot be applied: no Section 3 design ({design.internal_failure})")
        if not (design.internal.isps.holds and design.kyp.status == "certified"):
            return self.make(holds=None, method="numeric",
                             reason="cannot be applied: no ISPS certificate or no KYP certificate")
        result = design.small_gain
        numbers = {name: getattr(result, name) for name in _CONSTANTS if getattr(result, name) is not None}
        return self.make(holds=result.holds, method="numeric", reason=result.reason, numbers=numbers,
                         details={"result": result})

    def verify(self, spec, claim, earlier, memo):
        n = claim.numbers
        isps, kyp = earlier[ISPS.key].numbers, earlier[KYP.key].numbers
        if "a" not in isps or "Q" not in kyp:
            missing = [name for name, ok in (("ISPS certificate", "a" in isps), ("KYP certificate", "Q" in kyp))
                       if not ok]
            if any(k in n for k in ("k21", "ratio", "lhs")):
                raise Mismatch("constants stored although Theorem 3 cannot be applied")
            return None, "numeric", "Theorem 3 cannot be applied: no " + " and no ".join(missing)
        G_inf = earlier[ErrorDynamicsStructure.key].numbers["G_inf"]
        bound = error_dynamics_bound(kyp["P"], kyp["Q"], kyp["c"], G_inf)
        result = small_gain_condition(isps["a"], isps["b"], bound.k21, bound.gamma21, gamma12=isps["d"])
        for name in _CONSTANTS:
            value = getattr(result, name)
            if (name in n) != (value is not None):
                raise Mismatch(f"{name}: stored {n.get(name)} ≠ recomputed {value}")
            if value is not None:
                same_array(name, n[name], value)
        return result.holds, "numeric", result.reason


# -- the toolbox's own verdicts on the closed loop -------------------------------------------------
def certified_region(spec):
    """The box on which the hypotheses are checked (z-box × η-box), axes in the plant's state order:
    the region the simulation evidence draws its initial states from."""
    return spec.sets.z.product(spec.sets.eta).select(spec.plant.state_names)


def _x0_vector(spec) -> np.ndarray:
    return np.array([float(spec.simulation.x0.get(name, 0.0)) for name in spec.plant.state_names])


def evidence_runs(spec) -> tuple:
    """``(points, kinds)`` of the evidence runs of :class:`LongRuns`
    (:func:`~nmpnn_design.closed_loop.long_run.evidence_points` of the certified region with the spec's x0)."""
    return evidence_points(certified_region(spec), x0=_x0_vector(spec), interior=EVIDENCE_INTERIOR,
                           seed=EVIDENCE_SEED)


def evidence_options(spec) -> SimulationOptions:
    """The options of the evidence runs: the simulator's defaults without a wall-clock budget (a run's fate must not
    depend on the machine's speed, or ``verify`` could not re-derive it; the size estimate bounds the work instead)
    and the numeric guard :func:`~nmpnn_design.closed_loop.long_run.evidence_guard` of the certified region."""
    return SimulationOptions(wall_time=None, bound=evidence_guard(certified_region(spec)))


def closed_loop_runs(spec) -> int:
    """Closed-loop runs the claims of a design make, in runs of 20 s (every evidence run over the longest horizon,
    and the local-stability analysis): what :class:`~nmpnn_design.design.Design` and ``verify`` price before any work
    (:mod:`~nmpnn_design.controller.limits`)."""
    points, _ = evidence_runs(spec)
    return 1 + int(len(points) * LONG_HORIZON_MAX / _PRICED_HORIZON)


def stability_of(spec, simulator, controller, progress=None):
    """The local stability of :class:`LocalStabilityClaim`: the paper's law in the simulator's mode, the
    controller's state layout naming the states of an unstable mode, the certified region as the box where a
    missing equilibrium is looked for, with the transverse spectrum along φ ≥ φ0
    (:func:`~nmpnn_design.closed_loop.manifold.along_phi`); ``simulator`` built with :data:`STABILITY_OPTIONS`."""
    from ..closed_loop.local_stability import local_stability
    from ..closed_loop.manifold import along_phi

    region = certified_region(spec)
    result = local_stability(simulator, PAPER_LAW, state_layout=controller.state_layout,
                             box=np.column_stack([region.lower, region.upper]), progress=progress)
    return replace(result, along=along_phi(simulator, PAPER_LAW, state_layout=controller.state_layout,
                                           progress=progress))


def rebuilt_controller(spec, y_d_gain, memo):
    """The controller rebuilt from the spec and a stored y_d(η) = y_d_gain·η (for ``verify``; kept in the
    verification's ``memo``)."""
    def build():
        from ..controller.build import build_controller
        from ..section3.reference import y_d_function

        return build_controller(spec, reference=y_d_function(spec.plant.eta, y_d_gain), prove_bhat=False)

    return memo(("controller", _spec_key(spec), np.asarray(y_d_gain, float).tobytes()), build)


def rebuilt_simulator(spec, y_d_gain, memo, options=None):
    """A :class:`~nmpnn_design.closed_loop.simulate.Simulator` of :func:`rebuilt_controller` with ``options``."""
    from ..closed_loop.options import SimulationOptions
    from ..closed_loop.simulate import Simulator

    options = SimulationOptions() if options is None else options
    return memo(("simulator", _spec_key(spec), np.asarray(y_d_gain, float).tobytes(), options),
                lambda: Simulator(spec.plant, rebuilt_controller(spec, y_d_gain, memo), options))


def _spec_key(spec) -> str:
    return json.dumps(to_jsonable(spec.raw), sort_keys=True)


def _stored_gain(earlier):
    numbers = earlier[KcAdmissible.key].numbers
    return None if "y_d_gain" not in numbers else numbers["y_d_gain"]


def equilibrium_state(result):
    """The plant part x* of a :class:`~nmpnn_design.closed_loop.local_stability.LocalStability` equilibrium (plant state
    order), or None when none was found: the target of the evidence's "converged"."""
    if result.equilibrium is None:
        return None
    return np.array([result.equilibrium[name] for name in result.state_names if name in result.equilibrium
                     and name not in ("u", "y")], dtype=float)


class _OfTheClosedLoop(ClaimDef):
    """A claim decided on the closed loop itself; shared handling of "no Section 3 design, no loop".  ``verify``
    recomputes the claim on the controller rebuilt from the spec and the stored y_d(η) (:meth:`check`): the
    recomputed numbers must agree with the stored ones within their tolerances, and the stored verdict must
    follow from the stored numbers by the same decision function (docs/certificate.md, "Portable verdicts")."""

    failure_outcome = True
    reads = (KcAdmissible.key,)
    decided_by = "numeric"

    def result(self, design):                                        # pragma: no cover - abstract
        raise NotImplementedError

    def recompute(self, spec, gain, earlier, memo):                  # pragma: no cover - abstract
        raise NotImplementedError

    def from_result(self, result):                                   # pragma: no cover - abstract
        raise NotImplementedError

    def check(self, claim, fresh, result) -> tuple:                  # pragma: no cover - abstract
        """``(holds, method, message)`` of a stored ``claim`` against the ``fresh`` one (and its ``result``)."""
        raise NotImplementedError

    def compute(self, design):
        if design.internal_failure is not None:
            return self.make(holds=None, method=self.decided_by,
                             reason=f"no closed loop: no Section 3 design ({design.internal_failure})")
        return self.from_result(self.result(design))

    def verify(self, spec, claim, earlier, memo):
        gain = _stored_gain(earlier)
        if gain is None:
            if claim.numbers:
                raise Mismatch("numbers stored although there is no Section 3 design, hence no closed loop")
            return None, self.decided_by, "no closed loop: no Section 3 design"
        result = self.recompute(spec, np.asarray(gain, float), earlier, memo)
        fresh = self.from_result(result)
        if set(claim.numbers) != set(fresh.numbers):
            raise Mismatch(f"numbers {sorted(claim.numbers)} ≠ recomputed {sorted(fresh.numbers)}")
        return self.check(claim, fresh, result)


def _within(name: str, stored, recomputed, tolerance: float):
    """Raise :class:`Mismatch` unless |stored − recomputed| ≤ tolerance (NaN equals NaN)."""
    same_array(name, stored, recomputed, rtol=0.0, atol=tolerance)


class LocalStabilityClaim(_OfTheClosedLoop):
    """The toolbox's own verdict: the sampled-data loop (plant, controller and delay line at Td, the
    spec's feedthrough mode, the paper's law) linearised at its equilibrium is Schur-stable
    transversally to its manifold of equilibria (:mod:`nmpnn_design.closed_loop.local_stability`).

    Portable: the verdict is :func:`~nmpnn_design.closed_loop.local_stability.decide` of the stored numbers, and
    ``verify`` accepts recomputed numbers within their tolerances: the spectral radii within τ + τ′ (the stored
    and the recomputed ``radius_tolerance``, each an error estimate of its computation), τ itself within a
    factor :data:`TOLERANCE_FACTOR` of τ′ (neither widened nor narrowed), the checks of the point, the matrix
    and the manifold within half their limits, the integers exactly."""

    key = "closed_loop.local_stability"
    title = "Closed loop: local stability (sampled-data)"
    kind = "established"
    numbers = (Number("x_star", "(r + n_eta,)", optional=True, description="plant part of the equilibrium"),
               Number("u_star", optional=True, description="equilibrium input u* (generally not 0)"),
               Number("residual", optional=True, nonnegative=True,
                      description="‖Φ(S*) − S*‖∞/(1 + ‖S*‖∞) of the one-period map (limit RESIDUAL_LIMIT)"),
               Number("jacobian_mismatch", optional=True, nonnegative=True,
                      description="relative difference of the AD and expm transition matrices (limit MISMATCH_LIMIT)"),
               Number("spectral_radius", optional=True, nonnegative=True, description="max |λ| of the one-period transition matrix"),
               Number("transverse_spectral_radius", optional=True, nonnegative=True,
                      description="ρ_t = max |λ| without the eigenvalues 1 of the equilibrium manifold"),
               Number("radius_tolerance", optional=True, nonnegative=True,
                      description="τ, the error estimate of ρ_t: unstable when ρ_t > 1 + τ, stable when ρ_t < 1 − τ"),
               Number("manifold_dimension", integer=True, optional=True, nonnegative=True,
                      description="dimension of the manifold of equilibria (NN weights, φ): the null space of the "
                                  "algebraic Jacobian at the root"),
               Number("transverse_singular_value", optional=True, nonnegative=True,
                      description="first non-null singular value of that Jacobian over its largest (≥ SEPARATION "
                                  "separates the manifold from the transverse directions)"),
               Number("invariance", optional=True, nonnegative=True,
                      description="max |M T − T|/max(1, max |M|) on the tangent basis T (limit INVARIANCE_LIMIT)"),
               Number("manifold_order", optional=True, nonfinite=True,
                      description="order in ε of the re-solve distances (≥ ORDER_LIMIT confirms the manifold)"),
               Number("phi_grid", "(n_phi,)", optional=True, nonnegative=True,
                      description="φ of the points along the manifold through S* (φ0 + manifold.PHI_OFFSETS)"),
               Number("phi_radius", "(n_phi,)", optional=True, nonfinite=True,
                      description="ρ_t at each of them (expm route; NaN where no root): manifold.point_verdict "
                                  "against 1 with the band POINT_BAND"))
    witness = "the unstable eigenvalue (re, im), its modulus and rate log|λ|/Td (its mode in the reason)"
    method = ("numeric: equilibrium by Gauss–Newton on the one-period map, Jacobian by integrator "
              "sensitivities cross-checked with expm; the verdict from the numbers with the error estimate τ; "
              "verify recomputes the numbers")

    #: τ stored and τ′ recomputed must agree within this factor.  τ is max(floor, 10 × the AD/expm disagreement)
    #: plus 10 × the eigenvalue's distance to the expm spectrum (the floor
    #: :data:`~nmpnn_design.closed_loop.local_stability.RADIUS_TOLERANCE_FLOOR`; the rest is integrator noise,
    #: 1e-12–1e-11 on the plant library, the same with the compiled stepper and CVODES), so τ′/τ is 1 to a few parts
    #: in 10⁴ between machines.  A stored τ widened to move a verdict to undecided can therefore only do so for ρ_t
    #: within (2·factor + 1)·τ′ = 5τ′ of 1 — the threshold band, where machines may disagree and either verdict is
    #: portable.
    TOLERANCE_FACTOR = 2.0
    #: Agreement of the manifold's re-solve order (it is capped at 2; a tangent direction gives 2, a
    #: transverse one 1).
    ORDER_AGREEMENT = 0.4
    #: Agreement of the two error sizes of the point and the matrix (norms, so never negative): half their limits
    #: (:data:`~nmpnn_design.closed_loop.local_stability.RESIDUAL_LIMIT`, :data:`~nmpnn_design.closed_loop.local_stability.MISMATCH_LIMIT`);
    #: they are integrator noise, whose size differs between integrators (the compiled stepper, CVODES).
    ERROR_AGREEMENT = {"residual": RESIDUAL_LIMIT / 2, "jacobian_mismatch": MISMATCH_LIMIT / 2,
                       "invariance": INVARIANCE_LIMIT / 2}
    #: Agreement of ρ_t along φ.  No integrator is involved, but the point of the 160-dimensional manifold the
    #: rootfinder lands on moves with the rounding of its minimal-norm steps (a slow transverse direction amplifies it
    #: 10⁵ times), and the continuation along φ carries it on: measured between two processes, up to 1.1e-6 (tuned
    #: paper at φ0⁺) and 5.6e-5 (relative_degree_4 at φ0 + 10); eighteen times that.  ρ_t along φ decides no claim
    #: (it sets the long runs' horizon, from the stored numbers), so a point within 1e-3 of 1 is informative only.
    ALONG_AGREEMENT = 1e-3
    #: Agreement of the transverse singular value (relative to the largest): half of it plus 1e-13.  A singular
    #: value's rounding error is eps·√n of the largest, but the root itself moves between processes along the slow
    #: direction (above), and the slow singular value with it: measured 1.16e-11 against 9.7e-12 (relative_degree_4).
    SINGULAR_VALUE_AGREEMENT = 1e-13
    SINGULAR_VALUE_RTOL = 0.5

    def result(self, design):
        return design.local_stability

    @classmethod
    def singular_value_agreement(cls, value: float) -> float:
        """How far a recomputed transverse singular value may be from the stored ``value``."""
        return cls.SINGULAR_VALUE_RTOL * abs(value) + cls.SINGULAR_VALUE_AGREEMENT

    def recompute(self, spec, gain, earlier, memo):
        return memo(("stability", _spec_key(spec), gain.tobytes()),
                    lambda: stability_of(spec, rebuilt_simulator(spec, gain, memo, STABILITY_OPTIONS),
                                         rebuilt_controller(spec, gain, memo)))

    def from_result(self, result):
        numbers = {}
        if result.equilibrium is not None:
            numbers.update(x_star=equilibrium_state(result), u_star=result.equilibrium["u"], residual=result.residual)
        for name in ("jacobian_mismatch", "spectral_radius", "transverse_spectral_radius", "radius_tolerance",
                     "manifold_dimension", "transverse_singular_value", "invariance"):
            if getattr(result, name) is not None:
                numbers[name] = getattr(result, name)
        if result.manifold_check is not None:
            numbers["manifold_order"] = result.manifold_check["order"]
        if result.along:
            numbers["phi_grid"] = np.array([p.phi for p in result.along])
            numbers["phi_radius"] = np.array([np.nan if p.transverse_spectral_radius is None
                                              else p.transverse_spectral_radius for p in result.along])
        witness = None
        if result.witness is not None:
            w = result.witness
            witness = {"eigenvalue_re": w["eigenvalue"][0], "eigenvalue_im": w["eigenvalue"][1],
                       "modulus": w["modulus"], "rate": w["rate"]}
        return self.make(holds=result.holds, method="numeric", reason=result.reason, numbers=numbers,
                         witness=witness, details={"result": result})

    def check(self, claim, fresh, result):
        n, f = claim.numbers, fresh.numbers
        if "transverse_spectral_radius" not in n:
            return None, "numeric", f"no equilibrium, here too: {fresh.reason}"
        same_array("x_star", n["x_star"], f["x_star"], rtol=1e-6, atol=1e-9)
        same_array("u_star", n["u_star"], f["u_star"], rtol=1e-6, atol=1e-9)
        for name, tolerance in self.ERROR_AGREEMENT.items():
            if not n[name] >= 0:
                raise Mismatch(f"{name}: stored {n[name]!r}, but it is a norm (never negative)")
            _within(name, n[name], f[name], tolerance)
        same_array("manifold_dimension", n["manifold_dimension"], f["manifold_dimension"], rtol=0)
        _within("transverse_singular_value", n["transverse_singular_value"], f["transverse_singular_value"],
                self.singular_value_agreement(n["transverse_singular_value"]))
        if ("manifold_order" in n) and not (np.isnan(n["manifold_order"]) and np.isnan(f["manifold_order"])):
            _within("manifold_order", n["manifold_order"], f["manifold_order"], self.ORDER_AGREEMENT)
        if "phi_grid" in n:
            same_array("phi_grid", n["phi_grid"], f["phi_grid"], rtol=1e-12)
            _within("phi_radius", n["phi_radius"], f["phi_radius"], self.ALONG_AGREEMENT)
        tau, tau_here = n["radius_tolerance"], f["radius_tolerance"]
        if not (tau_here / self.TOLERANCE_FACTOR <= tau <= self.TOLERANCE_FACTOR * tau_here):
            raise Mismatch(f"radius_tolerance: stored {tau!r} is not within a factor {self.TOLERANCE_FACTOR:g} of the "
                           f"error estimate recomputed here, {tau_here!r}")
        for name in ("transverse_spectral_radius", "spectral_radius"):
            _within(name, n[name], f[name], tau + tau_here)
        holds, problems = decide(**{k: n.get(k) for k in DECIDING_NUMBERS})
        if (claim.witness is None) != (holds is not False):
            raise Mismatch("a witness is stored exactly when the stored numbers decide 'unstable'")
        if claim.witness is not None:
            if fresh.witness is None:
                raise Mismatch(f"an unstable eigenvalue is stored, none is recomputed: {fresh.reason}")
            if set(claim.witness) != set(fresh.witness) or not all(isinstance(v, float)
                                                                    for v in claim.witness.values()):
                raise Mismatch(f"witness: {sorted(claim.witness)} are not the numbers {sorted(fresh.witness)}")
            for name in ("eigenvalue_re", "eigenvalue_im", "modulus"):
                _within(f"witness.{name}", claim.witness[name], fresh.witness[name], tau + tau_here)
            _within("witness.rate", claim.witness["rate"], fresh.witness["rate"],
                    (tau + tau_here) / (result.Td * max(claim.witness["modulus"], 1e-300)))
        here = (f"recomputed here: ρ_t = {f['transverse_spectral_radius']:.10g} ± {tau_here:.2g} against the stored "
                f"{n['transverse_spectral_radius']:.10g} ± {tau:.2g}")
        words = {True: "locally stable", False: "unstable", None: "undecided"}[holds]
        return holds, "numeric", (f"{words} by the stored numbers ({'; '.join(problems) or 'no open check'}); "
                                  + here)


def _stored_masks(numbers, evidence, classes) -> list:
    """The stored ``fates`` of a claim over runs as ints, after checking ``n_runs`` and ``t_final`` against the runs
    re-run here and that each is a non-empty bit mask over ``classes``."""
    same_array("n_runs", numbers["n_runs"], len(evidence.fates), rtol=0)
    same_array("t_final", numbers["t_final"], evidence.t_final, rtol=0)
    masks = [int(m) for m in np.atleast_1d(np.asarray(numbers["fates"], float))]
    if len(masks) != numbers["n_runs"] or not all(0 < m < 1 << len(classes) for m in masks):
        raise Mismatch(f"fates {masks} are not {numbers['n_runs']} non-empty masks of the classes {classes}")
    return masks


def long_runs_of(spec, simulator, stability_simulator, controller, phi_radius, progress=None):
    """The evidence of :class:`LongRuns` (one definition of its runs): :func:`evidence_runs` over
    :func:`~nmpnn_design.closed_loop.long_run.long_horizon` of the ρ_t along φ (``phi_radius``, the local-stability
    claim's), "diverged" against the certified region's multiple, the end points of the converged runs among
    :func:`analysed_runs` analysed with ``stability_simulator``'s equations; ``simulator`` built with
    :func:`evidence_options`."""
    points, kinds = evidence_runs(spec)
    horizon = long_horizon(() if phi_radius is None else np.atleast_1d(phi_radius), simulator.closed_loop.Td)
    return long_run_evidence(simulator, stability_simulator, points, law=PAPER_LAW, t_final=horizon, kinds=kinds,
                             region=certified_region(spec), analysed=analysed_runs(kinds),
                             state_layout=controller.state_layout, progress=progress)


def analysed_runs(kinds) -> tuple:
    """The indices of the runs whose settling point is analysed: x0's and the first interior points,
    :data:`ANALYSED_RUNS` in all (the long runs before issue 29)."""
    return tuple(i for i, kind in enumerate(kinds) if kind in ("x0", "interior"))[:ANALYSED_RUNS]


class LongRuns(_OfTheClosedLoop):
    """Simulation evidence (not proof): the paper's controller from the origin, x0, every corner and face centre of
    the certified region and seeded interior points (:func:`evidence_runs`: 1 + [1] + 2ⁿ + 2n + 4 runs for n plant
    states), each long enough to be classified by rate (:mod:`nmpnn_design.closed_loop.long_run`): converged
    (exponential, with its rate), slowly converging (algebraic), bounded, drifting (an adaptive parameter not
    settling), failed, diverged (the plant left the certified region scaled 100 times, or became non-finite); large
    inputs and controller states are events, reported with their peaks, never a divergence; and where the converged
    runs among x0's and the first interior ones settle on the manifold of equilibria, with the transverse spectral
    radius there.

    The horizon is :func:`~nmpnn_design.closed_loop.long_run.long_horizon` of the stored ρ_t along φ (five time
    constants of the slowest stable point, 100–400 s).  Portable: each run is stored with the classes the thresholds'
    bands allow (:func:`~nmpnn_design.closed_loop.long_run.long_run_fates`), the verdict is
    :func:`~nmpnn_design.closed_loop.long_run.long_run_verdict` of the stored numbers, and ``verify`` re-runs every
    run: the classes must overlap, a run clearly decided here (bands ×
    :data:`~nmpnn_design.closed_loop.long_run.CLEAR_BAND_FACTOR`) must be stored with that class, a diverged run's
    time must agree, the rate, exponent, excursion and peak |u| of a run decided alike that completed without events
    must agree, and an analysed converged run's reached ρ_t; those of the other completed runs must be finite alike
    (a run on a threshold, that spikes or that stopped is integrator-sensitive: its numbers are informative)."""

    key = "closed_loop.long_runs"
    title = "Closed loop: runs from the certified region (corners, face centres, interior; classes by rate)"
    kind = "evidence"
    numbers = (Number("n_runs", integer=True, nonnegative=True,
                      description="runs: the origin, x0, 2^n corners, 2n face centres, interior points"),
               Number("t_final", unit="s", nonnegative=True, description="their horizon (long_run.long_horizon)"),
               Number("fates", "(n_runs,)", integer=True,
                      description="per run, the bit mask of the classes it may have (1 diverged, 2 failed, 4 drifting, "
                                  "8 converged, 16 slowly converging, 32 bounded; several bits: on a threshold)"),
               Number("rate", "(n_runs,)", nonfinite=True,
                      description="per run, the decay rate of |e|'s envelope over the last half (1/s; NaN if it stopped)"),
               Number("exponent", "(n_runs,)", nonfinite=True,
                      description="per run, the algebraic exponent of that envelope (|e| ~ t^exponent)"),
               Number("excursion", "(n_runs,)", nonfinite=True, nonnegative=True,
                      description="per run, the plant's largest distance from the box's centre in half-widths "
                                  "(diverged beyond long_run.DIVERGENCE_FACTOR)"),
               Number("peak_u", "(n_runs,)", nonfinite=True, nonnegative=True, description="per run, max |u|"),
               Number("events", "(n_runs,)", integer=True, nonnegative=True,
                      description="per run, the bit mask of its events (1 input spike: |u| > long_run.INPUT_SPIKE, "
                                  "2 controller bound: stopped at the numeric guard with the plant inside its multiple)"),
               Number("t_diverged", "(n_runs,)", nonfinite=True,
                      description="per run, when the plant left the box's multiple (NaN when it did not)"),
               Number("reached_phi", "(n_runs,)", nonfinite=True,
                      description="φ of the equilibrium an analysed converged run settles at (NaN for the others)"),
               Number("reached_radius", "(n_runs,)", nonfinite=True,
                      description="ρ_t there (manifold.point_verdict with the band POINT_BAND)"),
               Number("reached_distance", "(n_runs,)", nonfinite=True,
                      description="‖S(t_final) − S*‖∞/(1 + ‖S*‖∞) of the run's end from that equilibrium"))
    witness = ("the first run decided diverged (else the first analysed run settling at a transversally unstable "
               "point): its number, initial state and, when diverged, t_stop (when the plant left its box's multiple)")
    reads = (KcAdmissible.key, LocalStabilityClaim.key)
    method = (f"sampled: runs of {PAPER_LAW} from the origin, x0, every corner and face centre of the certified region "
              f"and {EVIDENCE_INTERIOR} seeded interior points over five time constants of the slowest stable point of "
              "the manifold (100–400 s), classified by rate; verify re-runs them")
    decided_by = "sampled"
    #: Agreement of a run's decay rate and algebraic exponent: relative, plus RATE_ATOL (measured between the compiled
    #: stepper and CVODES: 7e-5 relative on tuned paper_repaired's rates, 1.2e-2 on an exponent of −2.85; four times
    #: the largest).
    RATE_RTOL, RATE_ATOL = 5e-2, 1e-4
    #: Agreement of φ where a converged run settles, relative to 1 + |φ|: φ still creeps at the end of a run, by an
    #: amount the integrator sets (measured between the compiled stepper and CVODES: up to 5e-3 at φ = 1.25 and
    #: 4e-3 at φ = 2.2, i.e. 1.6e-3 of 1 + |φ|); its distance from the run's end agrees within half its value + 1e-4.
    PHI_RTOL = 1e-2
    #: Agreement of a completed run's excursion (relative): the plant's largest distance from the box's centre, set by
    #: the transient, which the integrators resolve alike to their tolerance.
    PEAK_RTOL = 1e-2
    #: Agreement of a completed run's peak |u| (relative): a sharp transient of u is integrator-sensitive even when the
    #: plant's is not (measured between the compiled stepper and CVODES: 8108 against 6735, 17 %, on pvtol_lateral's
    #: run 22, whose excursion agreed to 1e-3); wide enough for that, narrow enough to catch a spike made up or hidden.
    PEAK_U_RTOL = 0.5
    #: Agreement of a diverged run's time: relative, plus two sample periods (the time of an escape depends on the
    #: integrator's accuracy, its occurrence does not).
    T_STOP_RTOL = 0.05

    @classmethod
    def agreement(cls, name: str, value: float, Td: float) -> float:
        """How far a recomputed per-run number ``name`` may be from the stored ``value`` (sample period ``Td``; 0:
        equal, as for a non-finite value)."""
        if not np.isfinite(value):
            return 0.0
        value = abs(float(value))
        return {"rate": cls.RATE_RTOL * value + cls.RATE_ATOL, "exponent": cls.RATE_RTOL * value + cls.RATE_ATOL,
                "excursion": cls.PEAK_RTOL * value + 1e-12, "peak_u": cls.PEAK_U_RTOL * value + 1e-12,
                "t_diverged": cls.T_STOP_RTOL * value + 2 * Td, "reached_radius": POINT_BAND,
                "reached_phi": cls.PHI_RTOL * (1.0 + value), "reached_distance": 0.5 * value + 1e-4}.get(name, 0.0)

    def result(self, design):
        return design.long_runs

    def recompute(self, spec, gain, earlier, memo):
        radius = earlier[LocalStabilityClaim.key].numbers.get("phi_radius")
        key = None if radius is None else np.asarray(radius, float).tobytes()      # the horizon follows from it
        return memo(("long runs", _spec_key(spec), gain.tobytes(), key),
                    lambda: long_runs_of(spec, rebuilt_simulator(spec, gain, memo, evidence_options(spec)),
                                         rebuilt_simulator(spec, gain, memo, STABILITY_OPTIONS),
                                         rebuilt_controller(spec, gain, memo), radius))

    def from_result(self, evidence):
        witness = None
        if evidence.holds is False:
            first = long_run_verdict(evidence.fates, _reached(evidence, "transverse_spectral_radius"))[1]
            witness = _long_witness(evidence, first, evidence.behaviours[first].t_diverged
                                    if mask_classes(evidence.fates[first]) == ("diverged",) else None)
        b = evidence.behaviours
        numbers = {"n_runs": len(evidence.fates), "t_final": evidence.t_final, "fates": np.array(evidence.fates),
                   "rate": np.array([_nan(x.rate) for x in b]), "exponent": np.array([_nan(x.exponent) for x in b]),
                   "excursion": np.array([_nan(x.excursion) for x in b]), "peak_u": np.array([x.peak_u for x in b]),
                   "events": np.array([events_mask(x.events) for x in b]),
                   "t_diverged": np.array([_nan(x.t_diverged) for x in b]),
                   "reached_phi": np.array(_reached(evidence, "phi")),
                   "reached_radius": np.array(_reached(evidence, "transverse_spectral_radius")),
                   "reached_distance": np.array(_reached(evidence, "distance"))}
        return self.make(holds=evidence.holds, method="sampled", reason=evidence.reason, numbers=numbers,
                         witness=witness, details={"long_runs": evidence})

    def check(self, claim, fresh, evidence):
        n = claim.numbers
        masks = _stored_masks(n, evidence, LONG_RUN_CLASSES)
        for i, (stored, here, clear) in enumerate(zip(masks, evidence.fates, evidence.clear_fates)):
            if not stored & here:
                raise Mismatch(f"run {i + 1}: stored {'/'.join(mask_classes(stored))}, but here "
                               f"{'/'.join(mask_classes(here))}")
            if len(mask_classes(clear)) == 1 and stored != clear:
                raise Mismatch(f"run {i + 1}: stored {'/'.join(mask_classes(stored))}, but here it is clearly "
                               f"{mask_classes(clear)[0]} (one class with the bands widened {CLEAR_BAND_FACTOR:g} times)")
        per_run = {number.name: np.atleast_1d(np.asarray(n[number.name], float)) for number in self.numbers
                   if number.shape == "(n_runs,)" and number.name != "fates"}
        if any(v.size != len(masks) for v in per_run.values()):
            raise Mismatch(f"every per-run number must have {len(masks)} entries")
        events = [mask_events(m) for m in per_run["events"]]
        here = {name: np.array(_reached(evidence, attribute)) for name, attribute in
                (("reached_phi", "phi"), ("reached_radius", "transverse_spectral_radius"),
                 ("reached_distance", "distance"))}
        analysed = set(analysed_runs(evidence.kinds))
        for i, stored in enumerate(masks):
            classes, behaviour = mask_classes(stored), evidence.behaviours[i]
            if not (0 <= per_run["events"][i] < 1 << len(EVENTS)) or \
                    ("input spike" in events[i]) != bool(per_run["peak_u"][i] > INPUT_SPIKE):
                raise Mismatch(f"run {i + 1}: events {events[i]} do not follow from its peak |u| {per_run['peak_u'][i]!r}")
            if (classes == ("diverged",) and not np.isfinite(per_run["t_diverged"][i])) or \
                    ("diverged" not in classes and not np.isnan(per_run["t_diverged"][i])):
                raise Mismatch(f"run {i + 1}: a time of divergence is stored exactly when the run may have diverged "
                               f"({'/'.join(classes)}, t_diverged {per_run['t_diverged'][i]!r})")
            if classes == ("diverged",) and evidence.fates[i] == stored:
                _within(f"t_diverged[{i}]", per_run["t_diverged"][i], _nan(behaviour.t_diverged),
                        self.agreement("t_diverged", per_run["t_diverged"][i], evidence.Td))
            measured = (("rate", behaviour.rate), ("exponent", behaviour.exponent),
                        ("excursion", behaviour.excursion), ("peak_u", behaviour.peak_u))
            if not {"diverged", "failed"} & (set(classes) | set(mask_classes(evidence.fates[i]))):
                for name, value in measured:                 # a run that completed: its numbers are finite alike
                    if np.isfinite(per_run[name][i]) != np.isfinite(_nan(value)):
                        raise Mismatch(f"run {i + 1}: stored {name} {per_run[name][i]!r}, here {_nan(value)!r}")
            if len(classes) == 1 and evidence.fates[i] == stored and classes[0] not in ("diverged", "failed") \
                    and not events[i] and not behaviour.events:
                for name, value in measured:                 # decided alike, completed without events: they agree
                    mine = float(per_run[name][i])
                    _within(f"{name}[{i}]", mine, _nan(value), self.agreement(name, mine, evidence.Td))
            if classes != ("converged",) or i not in analysed:
                if not all(np.isnan(per_run[name][i]) for name in here):
                    raise Mismatch(f"run {i + 1} is not an analysed run stored decided converged, yet a point where it "
                                   "settles is")
            elif evidence.fates[i] == stored:
                for name in here:
                    _within(f"{name}[{i}]", per_run[name][i], here[name][i],
                            self.agreement(name, per_run[name][i], evidence.Td))
        radius = [None if np.isnan(r) else float(r) for r in per_run["reached_radius"]]
        holds, first = long_run_verdict(masks, radius)
        if (claim.witness is None) != (holds is not False):
            raise Mismatch("a witness is stored exactly when the stored numbers decide 'fails'")
        if claim.witness is not None:
            same_witness(claim.witness, _long_witness(evidence, first, per_run["t_diverged"][first]
                                                      if mask_classes(masks[first]) == ("diverged",) else None))
        return holds, "sampled", _stored_reason(n, evidence.kinds, first) + " (re-run here)"


def _stored_reason(n, kinds, first) -> str:
    """The reason of :class:`LongRuns` from its stored numbers (and the points' kinds, which follow from the spec)."""
    masks = [int(m) for m in np.atleast_1d(np.asarray(n["fates"], float))]
    radius = [None if np.isnan(r) else float(r) for r in np.atleast_1d(np.asarray(n["reached_radius"], float))]
    t_diverged = np.atleast_1d(np.asarray(n["t_diverged"], float))
    return long_run_reason(masks, radius, n["t_final"], first, kinds=kinds,
                           peak_u=list(np.atleast_1d(np.asarray(n["peak_u"], float))),
                           events=[mask_events(m) for m in np.atleast_1d(n["events"])],
                           t_diverged=None if first is None or np.isnan(t_diverged[first]) else float(t_diverged[first]))


def _long_witness(evidence, run: int, t_stop=None) -> dict:
    """The witness of :class:`LongRuns`: the failing run's number (1-based), its initial state by name and, when it
    diverged, ``t_stop`` (when the plant left its box's multiple)."""
    witness = {"run": float(run + 1), **dict(zip(evidence.state_names, map(float, evidence.initial_conditions[run])))}
    if t_stop is not None:
        witness["t_stop"] = float(t_stop)
    return witness


def _nan(value) -> float:
    return float("nan") if value is None else float(value)


def _reached(evidence, name: str) -> list:
    """Per run, the attribute ``name`` of the point it settles at (NaN without one)."""
    return [float("nan") if p is None or getattr(p, name) is None else float(getattr(p, name))
            for p in evidence.reached]


class ClosedLoopVerdict(ClaimDef):
    """The toolbox's verdict on the closed loop, set against Theorem 3.

    The closed loop is stable when the runs from the certified region (:class:`LongRuns`: the origin, x0, every corner
    and face centre, interior points) settle — converged, slowly converging or bounded, no adaptive parameter
    drifting — each analysed converged one at a transversally stable point of the manifold of equilibria.  The local
    stability at S*(φ0), the point of the manifold nearest the initial weights, is reported but does not decide: no
    trajectory need go there (the weights and φ move along the manifold as a run settles; docs/local-stability.md).
    The paper's Theorem 3 is *contradicted on this plant* (by simulation evidence) when Theorem 3 holds — all its
    hypotheses as the toolbox checks them, and (56) — and a run from inside the certified region is decided
    diverged (its plant left 100 times the region or became non-finite): the Remark after Theorem 3 concludes uniform
    ultimate boundedness, which that run refutes.  Input spikes and controller bounds are events, not divergence:
    they never contradict the theorem.  A run settling at a transversally unstable point does not refute it either
    (the verdict then fails without calling the theorem contradicted).  (The Remark's asymptotic stability for
    c0 = 0 is not tested: the sector bound is proved with an inflated c0 > 0.)  The reason is built from the verdict
    words, numbers and witnesses of the claims it reads, so ``verify`` derives the same reason (it is part of the
    conclusion's statement, which verify compares verbatim).
    """

    key = "closed_loop.verdict"
    title = "Closed loop: the toolbox's verdict vs Theorem 3"
    kind = "established"
    numbers = (Number("paper_contradicted", integer=True,
                      description="1 when Theorem 3 holds but a run from the certified region diverged"),)
    witness = "the witness of the runs (the diverged run, or the run settling at an unstable point)"
    reads = (SmallGain.key, LocalStabilityClaim.key, LongRuns.key)
    method = "the runs' (sampled evidence), from the claims above"

    def evaluate(self, design, earlier):
        return self._from(earlier)

    def verify(self, spec, claim, earlier, memo):
        fresh = self._from(earlier)
        same_array("paper_contradicted", claim.numbers["paper_contradicted"], fresh.numbers["paper_contradicted"],
                   rtol=0)
        same_witness(claim.witness, fresh.witness)
        return fresh.holds, fresh.method, fresh.reason

    def _from(self, earlier):
        local, runs, theorem = (earlier[k] for k in (LocalStabilityClaim.key, LongRuns.key, SmallGain.key))
        diverged = runs.holds is False and runs.witness is not None and "t_stop" in runs.witness
        contradicted = bool(theorem.holds is True and diverged)
        parts = f"runs {_long_text(runs)}; local stability at the equilibrium nearest the initial weights {_local_text(local)}"
        if contradicted:
            reason = ("THE PAPER'S THEOREM 3 IS CONTRADICTED ON THIS PLANT (simulation evidence): it holds — its "
                      "hypotheses as checked here and (56) — so it concludes uniform ultimate boundedness, yet the plant "
                      "of a run from inside the certified region diverged; " + parts)
        elif runs.holds is False:
            reason = ("the closed loop is not stable: a run's plant diverged or a run settles at an unstable point; "
                      + parts)
        elif runs.holds:
            reason = ("every run from the certified region settles, at transversally stable points when analysed; "
                      + parts)
        else:
            reason = "the closed loop's stability is undecided (a run drifts, failed or sits on a threshold); " + parts
        return self.make(holds=runs.holds, method=runs.method, reason=reason,
                         numbers={"paper_contradicted": int(contradicted)}, witness=runs.witness)


def _long_text(claim) -> str:
    """The runs' claim in words and stored numbers only."""
    n = claim.numbers
    if not n:
        return claim.verdict_word + " (no runs)"
    first = None
    if claim.witness is not None:
        first = int(claim.witness["run"]) - 1
    return f"{claim.verdict_word}: " + _stored_reason(n, (), first)


def _local_text(claim) -> str:
    """The local-stability claim in words and stored numbers only (no free text of another claim)."""
    n, w = claim.numbers, claim.witness
    text = claim.verdict_word
    if w:
        text += f": unstable eigenvalue |λ| = {w['modulus']:.8g} per Td (rate {w['rate']:.4g} /s)"
    elif "transverse_spectral_radius" in n:
        text += f": transverse spectral radius {n['transverse_spectral_radius']:.8g}"
    return text
