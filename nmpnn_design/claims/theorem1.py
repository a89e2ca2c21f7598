"""Claims of Section 3: the sector bound (2), P1/Q1 of (7), k_c against the corrected (13),
and Theorem 1's conclusion (the η-subsystem is ISPS with input e).

When the Section 3 design cannot be built (:class:`~nmpnn_design.core.errors.AssumptionError`,
e.g. a user k that does not stabilise F + gk, c1 ≥ ‖g‖, or no admissible k_c for ``"auto"``),
every claim of the section fails with that reason, no numbers, and the failing parameter as its
witness.  There are then no numbers to check, so ``verify`` re-runs the Section 3 design up to
the failure (deterministic; without the ISPS proof) and expects the same failing parameter.
Otherwise ``verify`` re-runs only the deterministic choices from the stored numbers: ``k = "lqr"``
(:func:`~nmpnn_design.section3.reference.choose_lqr_gain` with the stored sector constants) and k_c
(:func:`~nmpnn_design.section3.reference.choose_kc`, whose feasible set K decides the k_c claim).
"""

from __future__ import annotations

import numpy as np

from ..core.errors import AssumptionError
from ..core.sets import Box
from ..core.verdict import exceeds
from ..proofs.exact import fmpq_matrix, prove_positive_definite
from ..proofs.prover import PROOF_BOXES, prove
from ..section3.isps import (
    E_FACTORS,
    SEARCH_PROOFS,
    certify_isps,
    inner_error_range,
    isps_margin_function,
    level_in_box,
    origin_jacobian,
    tolerable_error,
)
from ..section3.reference import (
    KC_OPTIMALITY_TOLERANCE,
    SECTOR_INFLATIONS,
    choose_kc,
    choose_lqr_gain,
    design_gain,
    design_internal,
    design_lyapunov,
    inflated,
    kc_bounds,
    prove_sector,
    sector_betas,
    sector_bump,
    sector_lp,
    sector_margin_function,
)
from .assumptions import ModelFinite, Stabilizability
from .base import SEARCH_BOXES, ClaimDef, Mismatch, Number, replay, same_array, undecided_search, within_margin

__all__ = ["ISPS", "KcAdmissible", "Lyapunov", "Sector"]


class _Section3(ClaimDef):
    """A claim computed from the Section 3 design; shared handling of a design that failed."""

    failure_outcome = True

    def compute(self, design):
        failure = design.internal_failure
        if failure is not None:
            return self.make(holds=False, method="numeric",
                             reason=f"the Section 3 design could not be built: {failure}",
                             witness={"parameter": str(failure.parameter)})
        return self.compute_from(design, design.internal)

    def verify(self, spec, claim, earlier, memo):
        if not claim.numbers:
            return _verify_design_failure(spec, claim)
        return self.verify_numbers(spec, claim, earlier, memo)


def _verify_design_failure(spec, claim) -> tuple:
    parameter = claim.witness.get("parameter") if isinstance(claim.witness, dict) else None
    if not isinstance(parameter, str):
        raise Mismatch("no numbers stored, and no failing parameter as the witness")
    try:
        design_internal(spec, certify=False)
    except AssumptionError as exc:
        if exc.parameter != parameter:
            raise Mismatch(f"the Section 3 design fails on {exc.parameter}, not on {parameter}") from None
        return False, "numeric", f"the Section 3 design could not be built: {exc}"
    raise Mismatch("no numbers stored, but the Section 3 design can be built")


def _lyapunov_numbers(spec, earlier) -> tuple:
    """k, P1 and A = F + g k from the stored Lyapunov claim."""
    n = earlier[Lyapunov.key].numbers
    k = np.atleast_1d(np.asarray(n["k"], float))
    P1 = np.atleast_2d(np.asarray(n["P1"], float))
    return k, P1, spec.plant.F + np.outer(spec.plant.g, k)


class Sector(_Section3):
    """Assumption 1, second part: the conic sector bound (2) with c1 < ‖g‖."""

    key = "assumption1.sector"
    title = "Sector bound (2), c1 < ||g||"
    hypotheses = (ModelFinite.key,)
    numbers = (Number("c0"), Number("c1"), Number("c2"),
               Number("c_lp", "(3,)", "LP optimum of (c0, c1, c2) on the deterministic sample"),
               Number("inflation", description="ρ with c = (1 + ρ) c_lp + ρ (c0_bump, 0, 0)"),
               Number("c0_bump", description="added to c0 per unit ρ"),
               Number("n_samples", integer=True, nonnegative=True, description="points of the LP's sample"),
               Number("g_norm", nonnegative=True, description="‖g‖"), SEARCH_BOXES)
    proofs = ("sector",)
    method = ("proved (the LP constants inflated until interval branch and bound proves them); sampled when no "
              "inflation is proved (verify re-runs the search; a failed proof refutes only the fitted constants, "
              "not (2), so there is no witness)")

    def compute_from(self, design, internal):
        sector = internal.sector
        proved = sector.proof_verdict == "proved"
        proofs = {"sector": sector.proof["proof"]} if proved else {}
        numbers = {"c0": sector.c0, "c1": sector.c1, "c2": sector.c2, "c_lp": np.array(sector.c_lp),
                   "inflation": sector.inflation, "c0_bump": sector.c0_bump, "n_samples": sector.n_samples,
                   "g_norm": sector.g_norm}
        if not proved:
            numbers["search_boxes"] = sector.search_boxes
        # refuting the fitted (inflated) constants at a point does not refute Assumption 1: undecided
        return self.make(holds=sector.holds if proved else None, method="proved" if proved else "sampled",
                         reason=sector.reason, proofs=proofs, details={"result": sector}, numbers=numbers)

    def verify_numbers(self, spec, claim, earlier, memo):
        n, plant = claim.numbers, spec.plant
        same_array("g_norm", n["g_norm"], np.linalg.norm(plant.g))
        # c = (1 + ρ) c_lp + ρ (bump, 0, 0), and c_lp[0] is the tightest c0 for (c_lp[1], c_lp[2]) on
        # the LP's deterministic sample (to the LP's tolerance): pins c0, which a proof alone cannot.
        c_lp, rho = np.asarray(n["c_lp"], float), n["inflation"]
        if rho not in SECTOR_INFLATIONS:
            raise Mismatch(f"inflation {rho} is not one of the design's {SECTOR_INFLATIONS}")
        c = np.array([n["c0"], n["c1"], n["c2"]])
        same_array("c", c, inflated(c_lp, n["c0_bump"], rho))
        # the LP is deterministic and has no time budget: re-solved, it pins (c0, c1, c2) up to the inflation
        z1_range = spec.sets.z.range_of("z1")
        box, points, norms, lp = memo(("sector_lp", str(plant.delta_eta), z1_range, spec.sets.eta.lower.tobytes(),
                                           spec.sets.eta.upper.tobytes()),
                                          lambda: sector_lp(plant, z1_range, spec.sets.eta))
        same_array("n_samples", n["n_samples"], len(points), rtol=0)
        same_array("c0_bump", n["c0_bump"], sector_bump(norms))
        same_array("c_lp (the sector LP re-solved)", c_lp, lp, rtol=1e-6, atol=1e-9 * max(1.0, float(norms.max())))
        assumption1 = bool(n["c1"] < n["g_norm"])
        if not claim.proofs:           # the design's search (every inflation), re-run with its budget
            if rho != SECTOR_INFLATIONS[-1]:
                raise Mismatch(f"inflation {rho} stored for an unproved bound: the design keeps the largest, "
                               f"{SECTOR_INFLATIONS[-1]}")
            proof, _, _, spent = prove_sector(plant, c_lp, n["c0_bump"], box)
            return None, "sampled", undecided_search("the sector bound (2) with the LP constants", n, proof.holds,
                                                     proof.n_boxes, spent, PROOF_BOXES)
        result = replay(claim, "sector", sector_margin_function(plant, c), box, ">", 0.0)
        for smaller in SECTOR_INFLATIONS[:SECTOR_INFLATIONS.index(rho)]:       # the design stops at the first proof
            earlier_proof = prove(sector_margin_function(plant, inflated(c_lp, n["c0_bump"], smaller)), box, ">", 0.0,
                                  max_boxes=PROOF_BOXES)
            if earlier_proof.holds and within_margin(earlier_proof.n_boxes, PROOF_BOXES):
                raise Mismatch(f"inflation {rho} stored, but the design's search proves (2) at the smaller {smaller} "
                               f"(after {earlier_proof.n_boxes} boxes): the constants are not the design's")
        return assumption1, "proved", (f"sector bound proved with the stored constants ({result.reason}); "
                                       f"c1 < ‖g‖: {assumption1}")


class Lyapunov(_Section3):
    """Eq. (7): P1 = P1ᵀ ≻ 0 with (F + gk)ᵀP1 + P1(F + gk) = −Q1, Q1 ≻ 0."""

    key = "theorem1.lyapunov"
    title = "Eq. (7): P1, Q1 positive definite"
    numbers = (Number("k", "(n_eta,)", "gain of y_d = kη + v (5)"),
               Number("P1", "(n_eta, n_eta)", "Lyapunov matrix of (7)"),
               Number("Q1", "(n_eta, n_eta)", "−((F + gk)ᵀP1 + P1(F + gk))"))
    reads = ("assumption1.sector",)
    method = ("exact (rational LDLᵀ of P1 and of −(AᵀP1 + P1A) with A = F + gk formed exactly), and the "
              "condition β2σ_min(P1) < 1 that (9) needs")

    def compute_from(self, design, internal):
        lyap = internal.lyapunov
        return self.make(holds=lyap.holds, method="exact", reason=lyap.reason,
                         numbers={"k": internal.k, "P1": internal.P1, "Q1": internal.Q1},
                         details={"result": lyap})

    def verify_numbers(self, spec, claim, earlier, memo):
        plant, n = spec.plant, claim.numbers
        k, P1, A = _lyapunov_numbers(spec, {self.key: claim})
        Q1 = np.atleast_2d(np.asarray(n["Q1"], float))
        c = _sector_constants(earlier)
        if spec.internal.k == "lqr":                 # deterministic: the LQR family re-chosen with the stored c
            same_array("k (the LQR family re-chosen)", k, memo(
                ("lqr_gain", plant.F.tobytes(), plant.g.tobytes(), c, spec.sets.eta.lower.tobytes(),
                 spec.sets.eta.upper.tobytes(), spec.sets.z.range_of("z1"),
                 _q1_key(spec)),
                lambda: choose_lqr_gain(plant, c, spec.sets.eta, spec.sets.z.range_of("z1"), Q1=spec.internal.Q1).k))
        elif spec.internal.k == "place":             # deterministic: pins the k the spec asks for
            same_array("k", k, design_gain(plant.F, plant.g, spec.internal.k, spec.internal.poles).k)
        else:
            same_array("k", k, spec.internal.k, rtol=0)
        # (7) re-solved (the Lyapunov equation, or the LMI with its fixed scale σ_max(P1) ≤ 1; convex, no budget):
        # P1 sets κ and y_d(η), so it is the spec's design, not any P1 that satisfies (7)
        beta2 = sector_betas(c, k, plant.g)[1]
        lyap = memo(("lyapunov", A.tobytes(), _q1_key(spec), beta2),
                        lambda: design_lyapunov(A, Q1=spec.internal.Q1, beta2=beta2))
        if lyap.P1 is None:
            raise Mismatch(f"(7) re-solved has no solution: {lyap.reason}")
        same_array("P1 (eq. (7) re-solved)", P1, lyap.P1, rtol=1e-6, atol=1e-9 * float(np.abs(lyap.P1).max()))
        # −(AᵀP1 + P1A) with A = F + g k formed in rationals: (7) decided exactly for the stored k, P1
        Aq = fmpq_matrix(plant.F) + fmpq_matrix(plant.g.reshape(-1, 1)) * fmpq_matrix(k.reshape(1, -1))
        Pq = fmpq_matrix(P1)
        q_exact = -(Aq.transpose() * Pq + Pq * Aq)
        same_array("Q1 = −(AᵀP1 + P1A)", Q1, np.array([[float(q_exact[i, j]) for j in range(q_exact.ncols())]
                                                        for i in range(q_exact.nrows())]), rtol=1e-9, atol=1e-12)
        symmetric = bool(np.array_equal(P1, P1.T))
        p_ok, p_piv, _ = prove_positive_definite(Pq)
        q_ok, q_piv, _ = prove_positive_definite(q_exact)
        hidden = bool(beta2 * float(np.linalg.eigvalsh(P1).min()) < 1)
        holds = symmetric and p_ok and q_ok and hidden
        return holds, "exact", (f"exact LDLᵀ: P1 ≻ 0 {symmetric and p_ok} (min pivot {p_piv:.3g}), "
                                f"−(AᵀP1 + P1A) ≻ 0 {q_ok} (min pivot {q_piv:.3g}); β2σ_min(P1) < 1: {hidden}")


class KcAdmissible(_Section3):
    """Eq. (13), corrected: the k_c used lies in the admissible set."""

    key = "theorem1.kc"
    title = "Eq. (13): k_c admissible"
    numbers = (Number("k_c", description="the k_c of v(η) (9) used"),
               Number("kappa", description="κ = k_c/(‖g‖²(1 − β2σ_min(P1))): v = −κ gᵀP1η"),
               Number("beta1", description="β1 = c2 + c1‖k‖ (8)"),
               Number("beta2", description="β2 = c1/‖g‖ (8)"),
               Number("kc_lower_bound", nonfinite=True, description="lower end of the corrected (13) (nan: none)"),
               Number("kc_lower_bound_paper", description="the printed (13)'s bound"),
               Number("y_d_gain", "(n_eta,)", description="y_d(η) = y_d_gain·η = (k − κ P1 g)·η (5), (9): "
                                                          "the reference the controller uses"))
    reads = ("assumption1.sector", "theorem1.lyapunov")
    method = ("numeric (the admissible set from eigenvalues of the stored P1, Q1 and sector constants; "
              "k_c = \"auto\" re-chosen by the same deterministic rule)")

    def compute_from(self, design, internal):
        bound, choice = internal.kc_bound, internal.kc_choice
        return self.make(holds=choice.holds, method=choice.method, reason=choice.reason,
                         numbers={"k_c": internal.k_c, "kappa": internal.kappa, "beta1": internal.beta1,
                                  "beta2": internal.beta2,
                                  "kc_lower_bound": np.nan if bound.lower is None else bound.lower,
                                  "kc_lower_bound_paper": bound.paper_lower, "y_d_gain": internal.y_d_gain},
                         details={"kc_bound": bound, "kc_choice": choice})

    def verify_numbers(self, spec, claim, earlier, memo):
        n = claim.numbers
        c = _sector_constants(earlier)
        k, P1, A = _lyapunov_numbers(spec, earlier)
        Q1 = np.atleast_2d(np.asarray(earlier[Lyapunov.key].numbers["Q1"], float))
        g = spec.plant.g
        beta1, beta2 = sector_betas(c, k, g)
        same_array("beta1", n["beta1"], beta1)
        same_array("beta2", n["beta2"], beta2)
        bound = kc_bounds(A, P1, Q1, g, beta1, beta2, c[1], k=k, eta_box=spec.sets.eta,
                          z1_range=spec.sets.z.range_of("z1"))
        same_array("kc_lower_bound", n["kc_lower_bound"], np.nan if bound.lower is None else bound.lower,
                   rtol=1e-7)
        same_array("kc_lower_bound_paper", n["kc_lower_bound_paper"], bound.paper_lower)
        same_array("kappa", n["kappa"], n["k_c"] / bound.factor)
        same_array("y_d_gain", n["y_d_gain"], k - n["kappa"] * (P1 @ g))
        # the verdict is membership of the feasible set K (corrected (13), y_d(Ω_η) in the z1 box, tolerable
        # |e| > 0) of the stored k_c; for k_c = "auto" the stored k_c must also be the rule's choice: its
        # tolerable |e| the maximum re-computed from the stored numbers, up to KC_OPTIMALITY_TOLERANCE (the
        # maximiser of a flat t(κ) is not reproducible to the last digits, its value is)
        args = (bound, k, P1, Q1, g, beta1, c, spec.sets.eta, spec.sets.z.range_of("z1"))
        if spec.internal.k_c != "auto":
            same_array("k_c", n["k_c"], spec.internal.k_c, rtol=0)
        choice = memo(("kc_choice", float(n["k_c"])) + _kc_key(*args), lambda: _kc_choice(float(n["k_c"]), *args))
        if spec.internal.k_c == "auto":
            rule = memo(("kc_choice", "auto") + _kc_key(*args), lambda: _kc_choice("auto", *args))
            best, found = rule.tolerable_error, choice.tolerable_error
            if best is not None and not (found is not None and
                                         found >= best - KC_OPTIMALITY_TOLERANCE * max(abs(best), 1e-300)):
                raise Mismatch(f"k_c = {n['k_c']!r} is not the k_c = \"auto\" rule's choice: its tolerable |e| "
                               f"{found} is below the re-computed maximum {best} (k_c = {rule.k_c!r}) beyond the "
                               f"relative tolerance {KC_OPTIMALITY_TOLERANCE:g}")
        return choice.holds, choice.method, choice.reason


#: Relative band of the refutations of Theorem 1 (:func:`_refutation`): an eigenvalue's real part against 0
#: relative to the largest modulus, the inner e-range against 0 relative to the z1 box.
REFUTATION_BAND = 1e-9


def _refutation(eigs, e_inner: float, z1_range: tuple) -> tuple:
    """``(refuted, reason)`` of Theorem 1 without a certificate: the linearisation at the origin has an eigenvalue
    with Re > 0, or no e-range keeps z1 in its box (E_inner ≤ 0); each decided with the band
    :data:`REFUTATION_BAND` (a number on the threshold refutes nothing)."""
    eigs = np.atleast_1d(np.asarray(eigs, dtype=complex))
    real = float(np.max(eigs.real))
    if exceeds(real, 0.0, REFUTATION_BAND * max(1.0, float(np.max(np.abs(eigs))))):
        return True, f"the linearisation at the origin has eigenvalue {real:.6g} > 0: unstable"
    if exceeds(0.0, e_inner, REFUTATION_BAND * 0.5 * (z1_range[1] - z1_range[0])):
        return True, (f"y_d(η) leaves the z1 box on the η-box (margin {e_inner:.4g} ≤ 0): no e-range keeps z1 in its "
                      "operating set")
    return False, "no certificate stored and no refutation: undecided"


def _isps_search(spec, earlier, k, P1, kappa):
    """:func:`~nmpnn_design.section3.isps.certify_isps` as the design runs it, from the stored Section 3 numbers."""
    c = _sector_constants(earlier)
    numbers = earlier[KcAdmissible.key].numbers
    Q1 = np.atleast_2d(np.asarray(earlier[Lyapunov.key].numbers["Q1"], float))
    return certify_isps(spec.plant, k=k, P1=P1, Q1=Q1, kappa=kappa, k_c=numbers["k_c"], c=c,
                        beta1=sector_betas(c, k, spec.plant.g)[0], eta_box=spec.sets.eta,
                        z1_range=spec.sets.z.range_of("z1"))


def _q1_key(spec):
    """The spec's Q1 as a memo key (None: the LMI chooses it)."""
    return None if spec.internal.Q1 is None else np.asarray(spec.internal.Q1, float).tobytes()


def _sector_constants(earlier) -> tuple:
    """(c0, c1, c2) from the stored sector claim."""
    c = earlier[Sector.key].numbers
    return (c["c0"], c["c1"], c["c2"])


def _kc_key(bound, k, P1, Q1, g, beta1, c, eta_box, z1_range) -> tuple:
    """The memo key of a :func:`_kc_choice` for these stored numbers."""
    return (repr(bound.to_dict()), k.tobytes(), P1.tobytes(), Q1.tobytes(), g.tobytes(), beta1, c,
            eta_box.lower.tobytes(), eta_box.upper.tobytes(), z1_range)


def _kc_choice(spec_kc, bound, k, P1, Q1, g, beta1, c, eta_box, z1_range):
    """:func:`~nmpnn_design.section3.reference.choose_kc` from the stored numbers."""
    return choose_kc(spec_kc, bound, k=k, P1=P1, Q1=Q1, g=g, beta1=beta1, c=c, eta_box=eta_box, z1_range=z1_range)


class ISPS(_Section3):
    """Theorem 1's conclusion: dL1/dt ≤ −a‖η‖² + b e² + d on Ω_η × [e_lower, e_upper] (eqs. 10–14),
    proved with the true Δη, with a non-vacuous ultimate set.

    The claim's own verdict is True when the inequality is proved, False when it is refuted
    (the origin of the η-subsystem is unstable, or y_d(Ω_η) leaves the z1 box so that no e-range
    keeps z1 in its operating set), and None when no certificate was found.
    """

    key = "theorem1.isps"
    title = "Theorem 1: ISPS certificate"
    kind = "conclusion"
    hypotheses = (Stabilizability.key, Sector.key, Lyapunov.key, KcAdmissible.key)
    numbers = (Number("a", optional=True), Number("b", optional=True), Number("d", optional=True),
               Number("e_lower", optional=True), Number("e_upper", optional=True),
               Number("level_ultimate", optional=True, description="½σ̄(P1)(bE² + d)/a"),
               Number("tolerable_error", optional=True,
                      description="largest sup|e| whose ultimate set lies in the η-box"),
               Number("linearization_eigenvalues", "(n_eta,)", complex=True,
                      description="eigenvalues of ∂η̇/∂η at (η, e) = (0, 0)"),
               Number("e_inner", description="largest symmetric e-range keeping z1 = y_d − e in its box"),
               SEARCH_BOXES)
    proofs = ("isps",)
    method = ("proved (interval branch and bound with the true Δη); refuted by the linearisation; undecided when "
              "the search finds no proved, non-vacuous certificate (verify re-runs it)")

    def compute_from(self, design, internal):
        cert = internal.isps
        eigs = cert.linearization_eigenvalues
        e_inner = inner_error_range(internal.y_d_gain, design.spec.sets.eta, design.spec.sets.z.range_of("z1"))
        numbers = {"linearization_eigenvalues": np.asarray(eigs, dtype=complex), "e_inner": e_inner}
        proofs = {}
        refuted = _refutation(eigs, e_inner, design.spec.sets.z.range_of("z1"))[0]
        holds = True if cert.holds else (False if refuted else None)
        if holds is None:
            numbers["search_boxes"] = cert.search_boxes
        if cert.holds:
            numbers.update(a=cert.a, b=cert.b, d=cert.d, e_lower=cert.e_range[0], e_upper=cert.e_range[1],
                           level_ultimate=cert.level_ultimate, tolerable_error=cert.tolerable_error)
            proofs["isps"] = cert.proof["proof"]
        return self.make(holds=holds, method="proved" if cert.holds else "numeric", reason=cert.reason,
                         numbers=numbers, proofs=proofs, details={"result": cert})

    def verify_numbers(self, spec, claim, earlier, memo):
        n = claim.numbers
        k, P1, _ = _lyapunov_numbers(spec, earlier)
        kappa = earlier[KcAdmissible.key].numbers["kappa"]
        eigs = np.linalg.eigvals(origin_jacobian(spec.plant, k, P1, kappa))
        same_array("linearization_eigenvalues", np.sort_complex(np.atleast_1d(n["linearization_eigenvalues"])),
                   np.sort_complex(eigs.astype(complex)), rtol=1e-9, atol=1e-12)
        gain = k - kappa * (P1 @ spec.plant.g)
        E_inner = inner_error_range(gain, spec.sets.eta, spec.sets.z.range_of("z1"))
        same_array("e_inner", n["e_inner"], E_inner)
        if "a" not in n:                               # the design found no certificate
            refuted, why = _refutation(eigs, E_inner, spec.sets.z.range_of("z1"))
            if refuted:
                return False, "numeric", why
            # undecided: the design's search for the region, re-run from the stored numbers with its budget; it
            # decides when every proof it rests on and the whole search stayed within the margin of their budgets
            search = _isps_search(spec, earlier, k, P1, kappa)
            proof_boxes = search.proof["n_boxes"] if search.holds else 0
            decided_at = max(proof_boxes, -(-search.search_boxes // SEARCH_PROOFS))
            return None, "numeric", undecided_search("an ISPS certificate", n, True if search.holds else None,
                                                     decided_at, search.search_boxes, PROOF_BOXES)
        a, b, d, E = n["a"], n["b"], n["d"], n["e_upper"]
        if not (a > 0 and b >= 0 and d >= 0):          # (12)'s form: the ultimate level below needs b, d ≥ 0
            raise Mismatch(f"ISPS constants must satisfy a > 0, b ≥ 0, d ≥ 0; stored a = {a}, b = {b}, d = {d}")
        # the e-range is the design rule's: symmetric, E_inner (z1 stays in its box) shrunk by E_FACTORS
        if n["e_lower"] != -E or not any(np.isclose(E, E_inner * f, rtol=1e-12) for f in E_FACTORS):
            raise Mismatch(f"e-range [{n['e_lower']}, {E}] is not the design rule's ±{E_inner:.6g}·{list(E_FACTORS)}")
        box = spec.sets.eta.product(Box(("e",), [n["e_lower"]], [n["e_upper"]]))
        result = replay(claim, "isps", isps_margin_function(spec.plant, k, P1, kappa, a, b, d), box, ">", 0.0)
        level_box = level_in_box(P1, spec.sets.eta)
        sig_max = float(np.linalg.eigvalsh(P1).max())
        level_ultimate = 0.5 * sig_max * (b * E ** 2 + d) / a
        same_array("level_ultimate", n["level_ultimate"], level_ultimate)
        same_array("tolerable_error", n["tolerable_error"], tolerable_error(a, b, d, sig_max, level_box, E))
        if not level_ultimate <= level_box:          # compute stores (a, b, d) only for a non-vacuous certificate
            raise Mismatch(f"constants stored for a vacuous certificate: ultimate level {level_ultimate:.4g} > box "
                           f"level {level_box:.4g}")
        return True, "proved", (f"dL1/dt ≤ −a‖η‖² + b e² + d proved with the stored (a, b, d) = ({a:.4g}, {b:.4g}, "
                       f"{d:.4g}) ({result.n_leaves} leaves); ultimate level {level_ultimate:.4g} ≤ box level "
                       f"{level_box:.4g}")
