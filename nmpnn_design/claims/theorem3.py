"""The closed loop: Theorem 3 (the paper's conclusion) and what the toolbox establishes itself.

* :class:`SmallGain` — Theorem 3: the small-gain condition (56) for the interconnection of Σ_η and
  the error dynamics, from the ISPS constants (12) and the KYP bound (49);
* :class:`LocalStabilityClaim` — the toolbox's own verdict (kind ``established``): the sampled-data loop
  linearised at its equilibrium (docs/local-stability.md);
* :class:`SimulationRuns` — simulation evidence (kind ``evidence``): the paper's controller run from
  initial states in the certified region, counted per outcome;
* :class:`ClosedLoopVerdict` — the two together, set against Theorem 3: "the paper's theorem is
  contradicted on this plant" when Theorem 3 holds and the closed loop is not stable.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from ..closed_loop.basins import (
    CLEAR_BAND_FACTOR,
    CLEAR_RELATIVE_BAND,
    EVIDENCE_LABELS,
    OUTCOMES,
    evidence_initial_conditions,
    evidence_reason,
    evidence_verdict,
    mask_fates,
    mask_label,
    simulation_evidence,
)
from ..closed_loop.local_stability import DECIDING_NUMBERS, INVARIANCE_LIMIT, MISMATCH_LIMIT, RESIDUAL_LIMIT, decide
from ..closed_loop.long_run import CLEAR_BAND_FACTOR as LONG_CLEAR_FACTOR
from ..closed_loop.long_run import (
    LONG_HORIZON_MAX,
    LONG_RUN_CLASSES,
    long_horizon,
    long_run_evidence,
    long_run_reason,
    long_run_verdict,
    mask_classes,
)
from ..closed_loop.manifold import POINT_BAND
from ..closed_loop.options import SimulationOptions
from ..closed_loop.smallgain import error_dynamics_bound, small_gain_condition
from ..core import format as _format
from ..core.jsonable import to_jsonable
from .base import ClaimDef, Mismatch, Number, same_array, same_witness, weakest_method
from .theorem1 import ISPS, KcAdmissible
from .theorem2 import KYP, ErrorDynamicsStructure, Theorem2

__all__ = ["CLOSED_LOOP_RUNS", "EVIDENCE_HORIZON", "EVIDENCE_RUNS", "LONG_RUNS", "PAPER_LAW", "ClosedLoopVerdict", "LocalStabilityClaim", "LongRuns", "SimulationRuns", "SmallGain",
           "EVIDENCE_OPTIONS", "STABILITY_OPTIONS", "certified_region", "equilibrium_state", "evidence_of", "rebuilt_controller",
           "long_runs_of", "rebuilt_simulator", "stability_of"]

#: The control law of the paper's Theorem 3 (linear + adaptive NN + robustifying term).
PAPER_LAW = "L+ad-R"
#: Options of the simulation evidence: the simulator's defaults without a wall-clock budget (a run's fate must not
#: depend on the machine's speed, or ``verify`` could not re-derive it; the size estimate bounds the work instead).
EVIDENCE_OPTIONS = SimulationOptions(wall_time=None)
#: Integrator tolerances of the local-stability analysis: sensitivities sharper than a simulation's (no wall clock
#: either).
STABILITY_OPTIONS = SimulationOptions(rtol=1e-10, atol=1e-12, wall_time=None)
#: Number of closed-loop runs of the simulation evidence, and the seed of their initial states.
EVIDENCE_RUNS = 12
EVIDENCE_SEED = 0
#: Shortest horizon of an evidence run (s); the spec's t_final when longer.
EVIDENCE_HORIZON = 20.0
#: Runs of the long-horizon evidence (:class:`LongRuns`): the evidence's initial states after the origin.  Few:
#: each is up to LONG_HORIZON_MAX = 400 s, 20 evidence runs' worth (3 s with CVODES on a machine without a compiler).
LONG_RUNS = 3
#: Closed-loop runs the claims of a design make, in runs of EVIDENCE_HORIZON (each evidence run integrated twice, the
#: local-stability analysis and the long runs): what :class:`~nmpnn_design.design.Design` and ``verify`` price before any work (:mod:`~nmpnn_design.controller.limits`).
CLOSED_LOOP_RUNS = 2 * EVIDENCE_RUNS + 1 + int(LONG_RUNS * LONG_HORIZON_MAX / EVIDENCE_HORIZON)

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


def evidence_of(spec, simulator, target=None, progress=None):
    """The simulation evidence of :class:`SimulationRuns` for ``simulator`` (one definition of its runs);
    ``target``: the plant part of the closed loop's equilibrium, which converged runs settle at."""
    return simulation_evidence(simulator, certified_region(spec), n=EVIDENCE_RUNS, x0=_x0_vector(spec),
                               law=PAPER_LAW, t_final=max(EVIDENCE_HORIZON, spec.simulation.t_final), seed=EVIDENCE_SEED,
                               target=target, progress=progress)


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


class SimulationRuns(_OfTheClosedLoop):
    """Simulation evidence (not proof): the paper's controller from initial states in the certified region.

    Portable: every run is integrated twice and labelled with the classes it may have
    (:func:`~nmpnn_design.closed_loop.basins.run_fates`: one class when decided, several when sensitive); the verdict is
    :func:`~nmpnn_design.closed_loop.basins.evidence_verdict` of the stored labels.  ``verify`` re-runs every run on this
    machine (with whatever integrator it has) and accepts a run when the classes recorded and the classes found
    here overlap: a decided run must be found decided alike or sensitive with its class among the fates here;
    a sensitive run must be found with one of its fates.  No run found *clearly* decided here (one class with
    the bands widened :data:`~nmpnn_design.closed_loop.basins.CLEAR_BAND_FACTOR` times and to at least
    :data:`~nmpnn_design.closed_loop.basins.CLEAR_RELATIVE_BAND` of each threshold, so that an honest author's
    integrator disagreeing with itself more than this machine's does not make its certificate wrong) may be stored
    otherwise: a diverged run cannot be hidden as sensitive, nor a bounded one stored converged/bounded."""

    key = "closed_loop.simulations"
    title = "Closed loop: simulation evidence"
    kind = "evidence"
    numbers = (Number("n_runs", integer=True, nonnegative=True, description="runs from the certified region (z-box × η-box)"),
               *(Number(o, integer=True, nonnegative=True, description=f"runs labelled {o!r} (basins.run_fates)") for o in EVIDENCE_LABELS),
               Number("fates", "(n_runs,)", integer=True,
                      description="per run, the bit mask of the classes it may have (1 converged, 2 bounded, "
                                  "4 diverged, 8 failed; one bit: decided, several: sensitive)"),
               Number("t_final", unit="s", nonnegative=True, description="horizon of each run"))
    witness = "the initial state of the first run decided diverged (state names) and its stop time t_stop"
    reads = (KcAdmissible.key, LocalStabilityClaim.key)
    method = (f"sampled: {EVIDENCE_RUNS} runs of {PAPER_LAW} over max({EVIDENCE_HORIZON:g} s, t_final) (the origin, "
              "the spec's x0, seeded uniform points of the z-box × η-box), each integrated twice; verify re-runs them")
    decided_by = "sampled"
    #: Agreement of a witness run's stop time: relative, plus two sample periods (the time of an escape
    #: depends on the integrator's accuracy, its occurrence does not).
    T_STOP_RTOL = 0.05

    def result(self, design):
        return design.evidence

    def recompute(self, spec, gain, earlier, memo):
        target = earlier[LocalStabilityClaim.key].numbers.get("x_star")
        key = None if target is None else np.asarray(target, float).tobytes()
        return memo(("evidence", _spec_key(spec), gain.tobytes(), key),
                    lambda: evidence_of(spec, rebuilt_simulator(spec, gain, memo, EVIDENCE_OPTIONS), target))

    def from_result(self, evidence):
        witness = None
        if evidence.witness is not None:
            witness = dict(evidence.witness["x0"], t_stop=evidence.witness["t_stop"])
        return self.make(holds=evidence.holds, method="sampled", reason=evidence.reason,
                         numbers={"n_runs": len(evidence.outcomes), **evidence.counts,
                                  "fates": np.array(evidence.fates), "t_final": evidence.t_final},
                         witness=witness, details={"evidence": evidence})

    def check(self, claim, fresh, evidence):
        n = claim.numbers
        masks = _stored_masks(n, evidence, OUTCOMES)
        labels = [mask_label(m) for m in masks]
        for label in EVIDENCE_LABELS:
            same_array(label, n[label], labels.count(label), rtol=0)
        names = evidence.state_names
        for i, (stored, here, clear) in enumerate(zip(masks, evidence.fates, evidence.clear_fates)):
            x0 = _format.point(dict(zip(names, evidence.initial_conditions[i])), 5)
            if not stored & here:
                raise Mismatch(f"run {i + 1} from {x0}: stored {'/'.join(mask_fates(stored))}, but here "
                               f"{'/'.join(mask_fates(here))}")
            if len(mask_fates(clear)) == 1 and stored != clear:
                raise Mismatch(f"run {i + 1} from {x0}: stored {'/'.join(mask_fates(stored))}, but here it is clearly "
                               f"{mask_fates(clear)[0]} (one class with the bands widened {CLEAR_BAND_FACTOR:g} times "
                               f"and to at least {CLEAR_RELATIVE_BAND:g} of each threshold)")
        holds, first = evidence_verdict(labels)
        witness = None
        if first is not None:                 # the run decided diverged in the certificate diverges here too
            if claim.witness is None or "t_stop" not in claim.witness:
                raise Mismatch(f"run {first + 1} is decided diverged, but no witness with its t_stop is stored")
            witness = dict(zip(names, map(float, evidence.initial_conditions[first])), t_stop=claim.witness["t_stop"])
            _within("witness.t_stop", witness["t_stop"], float(evidence.t_stop[first]),
                    self.T_STOP_RTOL * witness["t_stop"] + 2 * evidence.Td)
        same_witness(claim.witness, witness)
        note = [i + 1 for i, (stored, here) in enumerate(zip(masks, evidence.fates)) if stored != here]
        reason = evidence_reason({label: labels.count(label) for label in EVIDENCE_LABELS}, len(labels),
                                 evidence.law, evidence.t_final, witness)
        return holds, "sampled", reason + (f" (re-run here: runs {note} found with other but overlapping fates)"
                                           if note else " (re-run here: every run alike)")


def long_runs_of(spec, simulator, stability_simulator, controller, phi_radius, progress=None):
    """The long-horizon evidence of :class:`LongRuns` (one definition of its runs): :data:`LONG_RUNS` of the
    evidence's initial states after the origin, over :func:`~nmpnn_design.closed_loop.long_run.long_horizon` of the
    ρ_t along φ (``phi_radius``, the local-stability claim's), the converged runs' end points analysed with
    ``stability_simulator``'s equations."""
    ics = evidence_initial_conditions(certified_region(spec).select(spec.plant.state_names), EVIDENCE_RUNS,
                                      x0=_x0_vector(spec), seed=EVIDENCE_SEED)[1:1 + LONG_RUNS]
    horizon = long_horizon(() if phi_radius is None else np.atleast_1d(phi_radius), simulator.closed_loop.Td)
    return long_run_evidence(simulator, stability_simulator, ics, law=PAPER_LAW, t_final=horizon,
                             state_layout=controller.state_layout, progress=progress)


class LongRuns(_OfTheClosedLoop):
    """Long-horizon evidence (not proof): a few runs of the paper's controller long enough to be classified by rate
    (:mod:`nmpnn_design.closed_loop.long_run`): converged (exponential, with its rate), slowly converging
    (algebraic), bounded, drifting (an adaptive parameter not settling), diverged; and where each converged run
    settles on the manifold of equilibria, with the transverse spectral radius there.

    The horizon is :func:`~nmpnn_design.closed_loop.long_run.long_horizon` of the stored ρ_t along φ (five time
    constants of the slowest stable point, 100–400 s).  Portable like :class:`SimulationRuns`: each run is stored
    with the classes the thresholds' bands allow (:func:`~nmpnn_design.closed_loop.long_run.long_run_fates`), the
    verdict is :func:`~nmpnn_design.closed_loop.long_run.long_run_verdict` of the stored numbers, and ``verify``
    re-runs every run: the classes must overlap, a run clearly decided here (bands ×
    :data:`~nmpnn_design.closed_loop.long_run.CLEAR_BAND_FACTOR`) must be stored with that class, and a converged
    run's rate and reached ρ_t must agree."""

    key = "closed_loop.long_runs"
    title = "Closed loop: long runs (rates, drift, where runs settle)"
    kind = "evidence"
    numbers = (Number("n_runs", integer=True, nonnegative=True, description="long runs"),
               Number("t_final", unit="s", nonnegative=True, description="their horizon (long_run.long_horizon)"),
               Number("fates", "(n_runs,)", integer=True,
                      description="per run, the bit mask of the classes it may have (1 diverged, 2 failed, 4 drifting, "
                                  "8 converged, 16 slowly converging, 32 bounded; several bits: on a threshold)"),
               Number("rate", "(n_runs,)", nonfinite=True,
                      description="per run, the decay rate of |e|'s envelope over the last half (1/s; NaN if it stopped)"),
               Number("exponent", "(n_runs,)", nonfinite=True,
                      description="per run, the algebraic exponent of that envelope (|e| ~ t^exponent)"),
               Number("reached_phi", "(n_runs,)", nonfinite=True,
                      description="φ of the equilibrium a converged run settles at (NaN for the others)"),
               Number("reached_radius", "(n_runs,)", nonfinite=True,
                      description="ρ_t there (manifold.point_verdict with the band POINT_BAND)"),
               Number("reached_distance", "(n_runs,)", nonfinite=True,
                      description="‖S(t_final) − S*‖∞/(1 + ‖S*‖∞) of the run's end from that equilibrium"))
    witness = "the first run that diverged or settles at a transversally unstable point: its index and initial state"
    reads = (KcAdmissible.key, LocalStabilityClaim.key)
    method = (f"sampled: {LONG_RUNS} runs of {PAPER_LAW} (the spec's x0 and seeded points of the certified region) over "
              "five time constants of the slowest stable point of the manifold (100–400 s), classified by rate; verify "
              "re-runs them")
    decided_by = "sampled"
    #: Agreement of a run's decay rate and algebraic exponent: relative, plus RATE_ATOL (measured between the compiled
    #: stepper and CVODES: 7e-5 relative on tuned paper_repaired's rates, 1.2e-2 on an exponent of −2.85; four times
    #: the largest).
    RATE_RTOL, RATE_ATOL = 5e-2, 1e-4
    #: Agreement of φ where a converged run settles, relative to 1 + |φ|: φ still creeps at the end of a run, by an
    #: amount the integrator sets (measured between the compiled stepper and CVODES: up to 5e-3 at φ = 1.25 and
    #: 4e-3 at φ = 2.2, i.e. 1.6e-3 of 1 + |φ|); its distance from the run's end agrees within half its value + 1e-4.
    PHI_RTOL = 1e-2

    def result(self, design):
        return design.long_runs

    @classmethod
    def rate_agreement(cls, value: float) -> float:
        """How far a recomputed rate or exponent may be from the stored ``value``."""
        return cls.RATE_RTOL * abs(value) + cls.RATE_ATOL if np.isfinite(value) else 0.0

    def recompute(self, spec, gain, earlier, memo):
        radius = earlier[LocalStabilityClaim.key].numbers.get("phi_radius")
        key = None if radius is None else np.asarray(radius, float).tobytes()      # the horizon follows from it
        return memo(("long runs", _spec_key(spec), gain.tobytes(), key),
                    lambda: long_runs_of(spec, rebuilt_simulator(spec, gain, memo, EVIDENCE_OPTIONS),
                                         rebuilt_simulator(spec, gain, memo, STABILITY_OPTIONS),
                                         rebuilt_controller(spec, gain, memo), radius))

    def from_result(self, evidence):
        witness = None
        if evidence.holds is False:
            witness = _long_witness(evidence, long_run_verdict(evidence.fates,
                                                               _reached(evidence, "transverse_spectral_radius"))[1])
        numbers = {"n_runs": len(evidence.fates), "t_final": evidence.t_final, "fates": np.array(evidence.fates),
                   "rate": np.array([_nan(b.rate) for b in evidence.behaviours]),
                   "exponent": np.array([_nan(b.exponent) for b in evidence.behaviours]),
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
                raise Mismatch(f"long run {i + 1}: stored {'/'.join(mask_classes(stored))}, but here "
                               f"{'/'.join(mask_classes(here))}")
            if len(mask_classes(clear)) == 1 and stored != clear:
                raise Mismatch(f"long run {i + 1}: stored {'/'.join(mask_classes(stored))}, but here it is clearly "
                               f"{mask_classes(clear)[0]} (one class with the bands widened {LONG_CLEAR_FACTOR:g} times)")
        radius = np.atleast_1d(np.asarray(n["reached_radius"], float))
        stored_points = {name: np.atleast_1d(np.asarray(n[name], float))
                         for name in ("reached_phi", "reached_radius", "reached_distance")}
        here = {name: np.array(_reached(evidence, attribute)) for name, attribute in
                (("reached_phi", "phi"), ("reached_radius", "transverse_spectral_radius"),
                 ("reached_distance", "distance"))}
        for i, stored in enumerate(masks):
            for name, value in (("rate", evidence.behaviours[i].rate), ("exponent", evidence.behaviours[i].exponent)):
                mine = float(np.atleast_1d(n[name])[i])
                _within(f"{name}[{i}]", mine, _nan(value), self.rate_agreement(mine))
            if mask_classes(stored) != ("converged",):
                if not all(np.isnan(values[i]) for values in stored_points.values()):
                    raise Mismatch(f"long run {i + 1} is not stored decided converged, yet a point where it settles is")
            elif evidence.fates[i] == stored:
                _within(f"reached_radius[{i}]", radius[i], here["reached_radius"][i], POINT_BAND)
                phi = stored_points["reached_phi"][i]
                _within(f"reached_phi[{i}]", phi, here["reached_phi"][i], self.PHI_RTOL * (1.0 + abs(phi)))
                distance = stored_points["reached_distance"][i]
                _within(f"reached_distance[{i}]", distance, here["reached_distance"][i], 0.5 * distance + 1e-4)
        holds, first = long_run_verdict(masks, [None if np.isnan(r) else float(r) for r in radius])
        if (claim.witness is None) != (holds is not False):
            raise Mismatch("a witness is stored exactly when the stored numbers decide 'fails'")
        if claim.witness is not None:
            same_witness(claim.witness, _long_witness(evidence, first))
        return holds, "sampled", long_run_reason(masks, [None if np.isnan(r) else float(r) for r in radius],
                                                 n["t_final"], first) + " (re-run here)"


def _long_witness(evidence, run: int) -> dict:
    """The witness of :class:`LongRuns`: the failing run's number (1-based) and its initial state by name."""
    return {"run": float(run + 1), **dict(zip(evidence.state_names, map(float, evidence.initial_conditions[run])))}


def _nan(value) -> float:
    return float("nan") if value is None else float(value)


def _reached(evidence, name: str) -> list:
    """Per long run, the attribute ``name`` of the point it settles at (NaN without one)."""
    return [float("nan") if p is None or getattr(p, name) is None else float(getattr(p, name))
            for p in evidence.reached]


class ClosedLoopVerdict(ClaimDef):
    """The toolbox's verdict on the closed loop, set against Theorem 3.

    The closed loop is stable when every run from the certified region stayed bounded and the long runs settle
    (:class:`LongRuns`: converged, slowly converging or bounded, no adaptive parameter drifting), each converged one
    at a transversally stable point of the manifold of equilibria.  The local stability at S*(φ0), the point of
    the manifold nearest the initial weights, is reported but does not decide: no trajectory need go there (the
    weights and φ move along the manifold as a run settles; docs/local-stability.md).  The paper's Theorem 3 is *contradicted on this plant* (by simulation evidence) when Theorem 3
    holds — all its hypotheses as the toolbox checks them, and (56) — and a run from inside the certified
    region diverges: the Remark after Theorem 3 concludes uniform ultimate boundedness, which that run
    refutes.  A locally unstable equilibrium whose runs stay bounded does not refute it (the equilibrium set
    is a manifold, and the runs can settle elsewhere on it): the verdict then fails without calling the
    theorem contradicted.  (The Remark's asymptotic stability for c0 = 0 is not tested: the sector bound is
    proved with an inflated c0 > 0.)  The reason is built from the verdict words, numbers and witnesses of
    the claims it reads, so ``verify`` derives the same reason (it is part of the conclusion's statement, which
    verify compares verbatim).
    """

    key = "closed_loop.verdict"
    title = "Closed loop: the toolbox's verdict vs Theorem 3"
    kind = "established"
    numbers = (Number("paper_contradicted", integer=True,
                      description="1 when Theorem 3 holds but a run from the certified region diverged"),)
    witness = "the witness of the failing part (the diverged run's initial state, or the unstable eigenvalue)"
    reads = (SmallGain.key, LocalStabilityClaim.key, SimulationRuns.key, LongRuns.key)
    method = "the weakest of its parts (sampled evidence, long runs), from the claims above"

    def evaluate(self, design, earlier):
        return self._from(earlier)

    def verify(self, spec, claim, earlier, memo):
        fresh = self._from(earlier)
        same_array("paper_contradicted", claim.numbers["paper_contradicted"], fresh.numbers["paper_contradicted"],
                   rtol=0)
        same_witness(claim.witness, fresh.witness)
        return fresh.holds, fresh.method, fresh.reason

    def _from(self, earlier):
        local, runs, long, theorem = (earlier[k] for k in (LocalStabilityClaim.key, SimulationRuns.key, LongRuns.key,
                                                             SmallGain.key))
        failing = [c for c in (runs, long) if c.holds is False]
        holds = False if failing else (True if runs.holds is True and long.holds is True else None)
        contradicted = bool(theorem.holds is True and runs.holds is False)
        parts = (f"simulation evidence {_runs_text(runs)}; long runs {_long_text(long)}; local stability at the "
                 f"equilibrium nearest the initial weights {_local_text(local)}")
        if contradicted:
            reason = ("THE PAPER'S THEOREM 3 IS CONTRADICTED ON THIS PLANT (simulation evidence): it holds — its "
                      "hypotheses as checked here and (56) — so it concludes uniform ultimate boundedness, yet a run "
                      "from inside the certified region diverged; " + parts)
        elif holds is False:
            reason = "the closed loop is not stable: a run diverged or settles at an unstable point; " + parts
        elif holds:
            reason = ("every run from the certified region stayed bounded and the long runs settle, at transversally "
                      "stable points when they converge; " + parts)
        else:
            reason = "the closed loop's stability is undecided (a long run drifts, failed or sits on a threshold); " + parts
        method = weakest_method(runs.method, long.method)
        witness = (([runs] if contradicted else []) + failing + [None])[0]
        return self.make(holds=holds, method=method, reason=reason,
                         numbers={"paper_contradicted": int(contradicted)},
                         witness=None if witness is None else witness.witness)


def _long_text(claim) -> str:
    """The long-run claim in words and stored numbers only."""
    n = claim.numbers
    if not n:
        return claim.verdict_word + " (no runs)"
    masks = [int(m) for m in np.atleast_1d(n["fates"])]
    radius = np.atleast_1d(np.asarray(n["reached_radius"], float))
    return f"{claim.verdict_word}: " + long_run_reason(masks, [None if np.isnan(r) else float(r) for r in radius],
                                                      n["t_final"], None)


def _local_text(claim) -> str:
    """The local-stability claim in words and stored numbers only (no free text of another claim)."""
    n, w = claim.numbers, claim.witness
    text = claim.verdict_word
    if w:
        text += f": unstable eigenvalue |λ| = {w['modulus']:.8g} per Td (rate {w['rate']:.4g} /s)"
    elif "transverse_spectral_radius" in n:
        text += f": transverse spectral radius {n['transverse_spectral_radius']:.8g}"
    return text


def _runs_text(claim) -> str:
    """The evidence claim in words and stored numbers only."""
    n, w = claim.numbers, claim.witness
    if not n:
        return claim.verdict_word + " (no runs)"
    counts = ", ".join(f"{n[o]} {o}" for o in EVIDENCE_LABELS if n[o])
    text = f"{claim.verdict_word} ({counts} of {n['n_runs']} runs over {n['t_final']:g} s)"
    if w:
        x0 = {k: v for k, v in w.items() if k != "t_stop"}
        text += f", the run from {_format.point(x0, 5)} diverged at t = {w['t_stop']:.4g} s"
    return text
