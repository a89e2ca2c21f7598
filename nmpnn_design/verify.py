"""Independent re-verification of a certificate (``nmpnn-design verify``).

Nothing in the file is trusted: the spec is re-parsed, the plant rebuilt and its hash
compared, and every claim is recomputed from the numbers stored in the file (residuals,
eigenvalues, exact tests, deterministic re-runs of sampled checks, rigorous re-proofs where
the file claims a proof) without calling the design solvers.  A claim is *confirmed* when the
recomputed verdict equals the stored one and every stored number agrees with the
recomputation.  A correctly failing claim is confirmed: verify checks honesty, not success.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

from fractions import Fraction

import casadi as ca
import flint
import numpy as np

from .certificate import TamperedNumber, decode, plant_hash
from .contraction import check_spec_contraction, contraction_functions, spec_contraction_inputs
from .errors import AssumptionError
from .internal import design_internal, exactly_positive_definite, kc_bounds, sector_bump, sector_samples
from .interval import prove
from .linear import companion_realization, error_dynamics_from_spec, poly_floats
from .smallgain import error_dynamics_bound, small_gain_condition
from .spr import prove_positive_definite, spr_test
from .isps import E_FACTORS, closed_loop_expressions, inner_error_range, level_in_box, tolerable_error
from .sets import Box
from .errors import NmpnnError
from .plant import check_stabilizability
from .spec import load_spec

#: Checks of the file itself rather than of a claim of the paper.
INTEGRITY_CHECKS = ("spec", "plant_hash", "claims")

#: Relative tolerance for numbers that are recomputed in floating point.
RTOL = 1e-9


@dataclass(frozen=True)
class ClaimCheck:
    """Outcome of re-checking one claim."""

    key: str
    stored_holds: Optional[bool]
    recomputed_holds: Optional[bool]
    confirmed: bool
    message: str


@dataclass(frozen=True)
class VerificationReport:
    """All checks of one certificate; ``passed`` iff every check is confirmed."""

    checks: tuple

    @property
    def passed(self) -> bool:
        return all(c.confirmed for c in self.checks)

    def table(self) -> str:
        def word(h, integrity):
            return "-" if integrity else {True: "holds", False: "fails", None: "undecided"}[h]
        rows = [("claim", "stored", "recomputed", "result", "message")]
        for c in self.checks:
            integrity = c.key in INTEGRITY_CHECKS
            rows.append((c.key, word(c.stored_holds, integrity), word(c.recomputed_holds, integrity),
                         "confirmed" if c.confirmed else "WRONG", c.message))
        widths = [max(len(r[i]) for r in rows) for i in range(4)]
        return "\n".join("  ".join(r[i].ljust(widths[i]) for i in range(4)) + "  " + r[4] for r in rows)


class _Mismatch(Exception):
    """A stored number or verdict disagrees with the recomputation."""


# -- helpers for the verifiers -------------------------------------------------------------
def same_array(name: str, stored, recomputed, rtol: float = RTOL, atol: float = 0.0):
    stored = np.asarray(stored, dtype=complex if np.iscomplexobj(stored) else float)
    recomputed = np.asarray(recomputed, dtype=stored.dtype)
    if stored.shape != recomputed.shape or not np.allclose(stored, recomputed, rtol=rtol, atol=atol,
                                                           equal_nan=True):
        raise _Mismatch(f"{name}: stored {np.array2string(stored, precision=10)} ≠ recomputed "
                        f"{np.array2string(recomputed, precision=10)}")


def same_witness(stored: Optional[dict], recomputed: Optional[dict], rtol: float = RTOL):
    if (stored is None) != (recomputed is None):
        raise _Mismatch(f"witness: stored {stored} ≠ recomputed {recomputed}")
    if stored is None:
        return
    if set(stored) != set(recomputed):
        raise _Mismatch(f"witness keys {sorted(stored)} ≠ {sorted(recomputed)}")
    for k in stored:
        same_array(f"witness.{k}", stored[k], recomputed[k], rtol=rtol, atol=1e-12)


# -- verifiers, one per claim key -------------------------------------------------------------
def _verify_stabilizability(spec, claim, claims) -> tuple:
    numbers = claim["numbers"]
    same_array("F", numbers["F"], spec.plant.F, rtol=0)
    same_array("g", numbers["g"], spec.plant.g, rtol=0)
    result = check_stabilizability(numbers["F"], numbers["g"])
    witness = None if result.witness is None else {"eigenvalue": result.witness}
    same_witness(claim["witness"], witness)
    return result.holds, result.reason


def _verify_input_sign(spec, claim, claims) -> tuple:
    result = spec.plant.check_input_sign(spec.sets.full)
    numbers = claim["numbers"]
    same_array("sign", numbers["sign"], result.sign, rtol=0)
    same_array("min_abs_value", numbers["min_abs_value"], result.min_abs_value, rtol=1e-7, atol=1e-12)
    same_witness(claim["witness"], result.witness, rtol=1e-7)
    if claim["witness"] is not None:
        w = claim["witness"]
        z = [w[n] for n in spec.plant.symbols.z_names]
        eta = [w[n] for n in spec.plant.symbols.eta_names]
        value = float(spec.plant.db_du_function(z, eta, w["u"]))
        if result.sign != 0 and result.sign * value > 0:
            raise _Mismatch(f"witness is no counterexample: ∂b/∂u = {value:.6g} has the sign {result.sign}")
    return result.holds, result.reason


def _verify_contraction(spec, claim, claims) -> tuple:
    """Re-prove (23) on the spec's box (the prover is deterministic for a decided verdict) and
    check that a stored witness really violates (23) by plain evaluation."""
    result = check_spec_contraction(spec)
    stored = claim["numbers"]
    for name in ("sign_margin", "ratio_margin", "contraction_bound"):
        recomputed = getattr(result, name)
        if (name in stored) != (recomputed is not None):
            raise _Mismatch(f"{name}: stored {stored.get(name)} ≠ recomputed {recomputed}")
        if recomputed is not None:
            same_array(name, stored[name], recomputed)
    same_witness(claim["witness"], result.witness)
    if claim["witness"] is not None:
        combined = contraction_functions(*spec_contraction_inputs(spec))["combined"]
        point = [claim["witness"][name] for name in spec.sets.full.names]
        value = float(combined(*point))
        if value > 0:
            raise _Mismatch(f"witness does not violate (23): min(b_u·b̂_u, 2|b̂_u| − |b_u|) = {value:.6g} > 0")
    return result.holds, result.reason


def _verify_sector(spec, claim, claims) -> tuple:
    """Re-prove ‖Δη‖ ≤ c0 + c1|z1| + c2‖η‖ on the box with the stored constants."""
    n = claim["numbers"]
    plant = spec.plant
    same_array("g_norm", n["g_norm"], np.linalg.norm(plant.g))
    # c = (1 + ρ) c_lp + ρ (bump, 0, 0), and c_lp[0] is the tightest c0 for (c_lp[1], c_lp[2]) on
    # the LP's deterministic sample (to the LP's tolerance): pins c0, which a proof alone cannot.
    c_lp, rho = np.asarray(n["c_lp"], float), n["inflation"]
    same_array("c", [n["c0"], n["c1"], n["c2"]], (1 + rho) * c_lp + rho * np.array([n["c0_bump"], 0, 0]))
    _, points, norms = sector_samples(plant, spec.sets.z.range_of("z1"), spec.sets.eta)
    same_array("n_samples", n["n_samples"], len(points), rtol=0)
    same_array("c0_bump", n["c0_bump"], sector_bump(norms))
    tightest = max(0.0, float(np.max(norms - c_lp[1] * np.abs(points[:, 0])
                                     - c_lp[2] * np.linalg.norm(points[:, 1:], axis=1))))
    if not 0 <= c_lp[0] - tightest <= 1e-7 * max(1.0, float(norms.max())):
        raise _Mismatch(f"c_lp[0] = {c_lp[0]:.12g} is not the tightest c0 = {tightest:.12g} on the sample")
    z1, eta = plant.z[0], plant.eta
    margin = n["c0"] + n["c1"] * ca.fabs(z1) + n["c2"] * ca.norm_2(eta) - ca.norm_2(plant.delta_eta)
    box = spec.sets.z.select(["z1"]).product(spec.sets.eta)
    proof = prove(ca.Function("sector", [z1, eta], [margin]), box, ">=", 0.0)
    assumption1 = n["c1"] < n["g_norm"]
    holds = {"proved": assumption1, "refuted": False}.get(proof.verdict)
    if claim["method"] == "proved" and proof.verdict != "proved":
        raise _Mismatch(f"the stored sector constants are not proved on the box: {proof.reason}")
    return holds, f"sector bound {proof.verdict} with the stored constants; c1 < ‖g‖: {assumption1}"


def _internal_matrices(spec, claims) -> tuple:
    n = claims["theorem1.lyapunov"]["numbers"]
    k = np.atleast_1d(np.asarray(n["k"], float))
    P1 = np.atleast_2d(np.asarray(n["P1"], float))
    return k, P1, spec.plant.F + np.outer(spec.plant.g, k)


def _verify_lyapunov(spec, claim, claims) -> tuple:
    """Q1 = −(AᵀP1 + P1A) exactly for the stored P1 and k; P1, Q1 ≻ 0 in exact rationals."""
    k, P1, A = _internal_matrices(spec, claims)
    Q1 = np.atleast_2d(np.asarray(claim["numbers"]["Q1"], float))
    residual = np.linalg.norm(A.T @ P1 + P1 @ A + Q1) / max(1.0, np.linalg.norm(Q1))
    if residual > 1e-9:
        raise _Mismatch(f"Lyapunov residual ‖AᵀP1 + P1A + Q1‖/‖Q1‖ = {residual:.3g}")
    if spec.internal.k != "lqr" and spec.internal.k != "place":
        same_array("k", k, spec.internal.k, rtol=0)
    holds = exactly_positive_definite(P1) and exactly_positive_definite(-(A.T @ P1 + P1 @ A))
    return holds, (f"residual {residual:.2e}; eig P1 {np.linalg.eigvalsh(P1)}, "
                   f"eig Q1 {np.linalg.eigvalsh(Q1)}; exact LDLᵀ: {'positive definite' if holds else 'NOT PD'}")


def _verify_kc(spec, claim, claims) -> tuple:
    """β1, β2 from the sector constants, the corrected and printed bounds of (13), and the
    verdict on the stored k_c, recomputed from the stored numbers (no solver)."""
    n = claim["numbers"]
    c = claims["assumption1.sector"]["numbers"]
    k, P1, A = _internal_matrices(spec, claims)
    Q1 = np.atleast_2d(np.asarray(claims["theorem1.lyapunov"]["numbers"]["Q1"], float))
    g = spec.plant.g
    beta1 = c["c2"] + c["c1"] * float(np.linalg.norm(k))
    beta2 = c["c1"] / float(np.linalg.norm(g))
    same_array("beta1", n["beta1"], beta1)
    same_array("beta2", n["beta2"], beta2)
    bound = kc_bounds(A, P1, Q1, g, beta1, beta2, c["c1"], k=k, eta_box=spec.sets.eta,
                      z1_range=spec.sets.z.range_of("z1"))
    same_array("kc_lower_bound", n["kc_lower_bound"], bound.lower if bound.lower is not None else np.nan,
               rtol=1e-7)
    same_array("kc_lower_bound_paper", n["kc_lower_bound_paper"], bound.paper_lower)
    same_array("kappa", n["kappa"], n["k_c"] / bound.factor)
    if spec.internal.k_c != "auto":
        same_array("k_c", n["k_c"], spec.internal.k_c, rtol=0)
    return bound.admits(n["k_c"]), bound.reason


def _verify_isps(spec, claim, claims) -> tuple:
    """Re-prove dL1/dt ≤ −a‖η‖² + b e² + d on Ω_η × [e_lower, e_upper] with the true Δη; a
    failing certificate must be backed by an unstable linearisation at the origin."""
    n = claim["numbers"]
    k, P1, _ = _internal_matrices(spec, claims)
    kappa = claims["theorem1.kc"]["numbers"]["kappa"]
    eta, e, eta_dot, dL1 = closed_loop_expressions(spec.plant, k, P1, kappa)
    jac = np.array(ca.Function("J", [eta, e], [ca.jacobian(eta_dot, eta)])(np.zeros(spec.plant.n_eta), 0.0))
    eigs = np.linalg.eigvals(np.atleast_2d(jac))
    same_array("linearization_eigenvalues", np.sort_complex(np.atleast_1d(n["linearization_eigenvalues"])),
               np.sort_complex(eigs.astype(complex)), rtol=1e-9, atol=1e-12)
    if "a" not in n:                               # the design found no certificate
        unstable = float(np.max(eigs.real)) > 0
        return (False if unstable else None), (f"linearisation at the origin has eigenvalue "
                                               f"{np.max(eigs.real):.6g} > 0: the origin is unstable"
                                               if unstable else "no unstable linearisation backs the failure")
    a, b, d = n["a"], n["b"], n["d"]
    # the e-range is the design rule's: symmetric, E_inner (z1 stays in its box) halved j times
    gain = k - kappa * (P1 @ spec.plant.g)
    E_inner = inner_error_range(gain, spec.sets.eta, spec.sets.z.range_of("z1"))
    E = n["e_upper"]
    if n["e_lower"] != -E or not any(np.isclose(E, E_inner * f, rtol=1e-12) for f in E_FACTORS):
        raise _Mismatch(f"e-range [{n['e_lower']}, {E}] is not the design rule's "
                        f"±{E_inner:.6g}·{list(E_FACTORS)}")
    margin = -a * ca.sumsqr(eta) + b * e ** 2 + d - dL1
    box = spec.sets.eta.product(Box(("e",), [n["e_lower"]], [n["e_upper"]]))
    proof = prove(ca.Function("isps", [eta, e], [margin]), box, ">=", 0.0, max_seconds=20.0)
    level_box = level_in_box(P1, spec.sets.eta)
    sig_max = float(np.linalg.eigvalsh(P1).max())
    level_ultimate = 0.5 * sig_max * (b * E ** 2 + d) / a if a > 0 else np.inf
    same_array("level_ultimate", n["level_ultimate"], level_ultimate)
    same_array("tolerable_error", n["tolerable_error"], tolerable_error(a, b, d, sig_max, level_box, E))
    holds = proof.verdict == "proved" and a > 0 and level_ultimate <= level_box
    return holds, (f"inequality {proof.verdict} with the stored (a, b, d) = ({a:.4g}, {b:.4g}, {d:.4g}); "
                   f"ultimate level {level_ultimate:.4g} ≤ box level {level_box:.4g}: "
                   f"{level_ultimate <= level_box}")


def _verify_internal_failure(spec, claim, claims) -> tuple:
    """The Section 3 design could not be built: re-run it and expect the same failing parameter."""
    try:
        design_internal(spec, certify=False)
    except AssumptionError as exc:
        if exc.parameter != claim["details"].get("parameter"):
            raise _Mismatch(f"fails on {exc.parameter}, not on {claim['details'].get('parameter')}")
        return False, str(exc)
    return True, "the Section 3 design succeeds"


def _verify_error_dynamics(spec, claim, claims) -> tuple:
    """Rebuild G, Ḡ and every structural check of Section 4.2 exactly from the spec."""
    ed = error_dynamics_from_spec(spec)
    n = claim["numbers"]
    for name, value in (("closed_loop", poly_floats(ed.closed_loop_poly)), ("G_num", poly_floats(ed.G.num)),
                        ("G_den", poly_floats(ed.G.den)), ("Gbar_num", poly_floats(ed.Gbar.num)),
                        ("Gbar_den", poly_floats(ed.Gbar.den)), ("G_ad_dc", ed.gad_dc), ("G_inf", ed.G_inf),
                        ("Tinv_hinf", ed.filter.hinf_norm), ("rho", ed.rho), ("p", ed.p)):
        same_array(name, n[name], value)
    checks = (ed.closed_loop.is_hurwitz, ed.complete, ed.deg_nad_le_deg_dl, ed.gad_dc_nonzero,
              ed.gad_hurwitz.is_hurwitz, ed.degree_rule_holds, ed.filter.hinf_holds,
              ed.filter.no_overshoot == "holds")
    return all(checks), "rebuilt exactly from the spec"


def _gbar(claims) -> tuple:
    n = claims["section42.error_dynamics"]["numbers"]
    return np.atleast_1d(n["Gbar_num"]), np.atleast_1d(n["Gbar_den"])


def _verify_spr(spec, claim, claims) -> tuple:
    """The exact SPR test (rational arithmetic) on the stored Ḡ; witness and margin compared."""
    result = spr_test(*_gbar(claims))
    same_array("margin", claim["numbers"]["margin"], result.margin, rtol=1e-7)
    same_array("limit_at_infinity", claim["numbers"]["limit_at_infinity"], result.limit_at_infinity, rtol=1e-9)
    witness = None if result.witness_omega is None else {"omega": result.witness_omega,
                                                         "re_G": result.re_at_witness}
    same_witness(claim["witness"], witness, rtol=1e-7)
    return result.is_spr, result.reason


def _verify_kyp(spec, claim, claims) -> tuple:
    """Exact re-proof of (33)-(34) from the stored P: the realization is rebuilt exactly, P is
    projected exactly onto {P = Pᵀ : P b = c}, Q = −(AᵀP + PA) computed in rationals, and both are
    proved positive definite by exact LDLᵀ; stored Q and decay rate must agree.  Without a
    certificate the claim must agree with the exact frequency test (KYP lemma)."""
    frequency = spr_test(*_gbar(claims))
    n = claim["numbers"]
    if "P" not in n:
        same_witness(claim["witness"], None if frequency.witness_omega is None else
                     {"omega": frequency.witness_omega, "re_G": frequency.re_at_witness}, rtol=1e-7)
        if frequency.is_spr:
            return None, "Ḡ is SPR, so a certificate exists, but none is stored"
        return False, f"no P can exist: {frequency.reason}"
    real = companion_realization(frequency.G)
    for name in ("A", "b", "c"):
        same_array(name, n[name], getattr(real, name), rtol=0, atol=0)
    A = [[Fraction(x) for x in row] for row in real.A_exact]
    b = [Fraction(x) for x in real.b_exact]
    c = [Fraction(x) for x in real.c_exact]
    P = [[Fraction(float(x)) for x in row] for row in np.asarray(n["P"], float)]
    dim = len(b)
    if any(P[i][j] != P[j][i] for i in range(dim) for j in range(dim)):
        raise _Mismatch("P is not symmetric")
    r = [sum(P[i][j] * b[j] for j in range(dim)) - c[i] for i in range(dim)]
    bb = sum(x * x for x in b)
    br = sum(x * y for x, y in zip(b, r))
    P = [[P[i][j] - (r[i] * b[j] + b[i] * r[j]) / bb + br * b[i] * b[j] / bb ** 2 for j in range(dim)]
         for i in range(dim)]                                       # now P b = c exactly
    Pf = np.array([[float(x) for x in row] for row in P])
    same_array("P (projected onto P b = c)", n["P"], Pf, rtol=1e-9, atol=1e-12 * np.abs(Pf).max())
    Q = [[-(sum(A[k][i] * P[k][j] for k in range(dim)) + sum(P[i][k] * A[k][j] for k in range(dim)))
          for j in range(dim)] for i in range(dim)]
    Qf = np.array([[float(x) for x in row] for row in Q])
    same_array("Q = −(AᵀP + PA)", n["Q"], Qf, rtol=1e-9, atol=1e-12 * np.abs(Qf).max())
    same_array("decay_rate", n["decay_rate"], np.linalg.eigvals(np.linalg.solve(Pf, Qf)).real.min(), rtol=1e-6)
    to_mat = lambda M: flint.fmpq_mat(dim, dim, [flint.fmpq(x.numerator, x.denominator) for row in M for x in row])
    p_ok, p_piv, _ = prove_positive_definite(to_mat(P))
    q_ok, q_piv, _ = prove_positive_definite(to_mat(Q))
    return (p_ok and q_ok), (f"P b = c after exact projection; exact LDLᵀ: P ≻ 0 {p_ok} (min pivot "
                             f"{p_piv:.3g}), Q ≻ 0 {q_ok} (min pivot {q_piv:.3g}); exact test: SPR {frequency.is_spr}")


def _verify_small_gain(spec, claim, claims) -> tuple:
    """(56) recomputed from the stored ISPS constants and the stored KYP Q, c and G_inf."""
    n = claim["numbers"]
    isps = claims.get("theorem1.isps", {}).get("numbers", {})
    kyp = claims.get("section42.kyp", {}).get("numbers", {})
    if "a" not in isps or "Q" not in kyp:
        missing = [name for name, ok in (("ISPS certificate", "a" in isps), ("KYP certificate", "Q" in kyp))
                   if not ok]
        if any(k in n for k in ("k21", "ratio", "lhs")):
            raise _Mismatch("constants stored although Theorem 3 cannot be applied")
        stored_isps_holds = claims.get("theorem1.isps", {}).get("holds")
        holds = None if stored_isps_holds is None and "Q" in kyp else False
        return holds, "Theorem 3 cannot be applied: no " + " and no ".join(missing)
    G_inf = claims["section42.error_dynamics"]["numbers"]["G_inf"]
    bound = error_dynamics_bound(kyp["P"], kyp["Q"], kyp["c"], G_inf)
    result = small_gain_condition(isps["a"], isps["b"], bound.k21, bound.gamma21, gamma12=isps["d"])
    for name in ("k11", "gamma11", "gamma12", "k21", "gamma21", "ratio", "eps1", "eps2", "lhs"):
        value = getattr(result, name)
        if (name in n) != (value is not None):
            raise _Mismatch(f"{name}: stored {n.get(name)} ≠ recomputed {value}")
        if value is not None:
            same_array(name, n[name], value)
    return result.holds, result.reason


#: claim key -> verifier(spec, decoded claim, decoded claims by key) -> (holds, message)
VERIFIERS: dict = {
    "assumption1.stabilizability": _verify_stabilizability,
    "assumption2.input_sign": _verify_input_sign,
    "assumption3.contraction": _verify_contraction,
    "assumption1.sector": _verify_sector,
    "theorem1.lyapunov": _verify_lyapunov,
    "theorem1.kc": _verify_kc,
    "theorem1.isps": _verify_isps,
    "theorem1.design": _verify_internal_failure,
    "section42.error_dynamics": _verify_error_dynamics,
    "section42.spr": _verify_spr,
    "section42.kyp": _verify_kyp,
    "theorem3.small_gain": _verify_small_gain,
}

#: Claims every certificate must contain (the design stages' alternatives are handled in
#: :func:`required_claims`).
ALWAYS_REQUIRED = ("assumption1.stabilizability", "assumption2.input_sign", "assumption3.contraction",
                   "section42.error_dynamics", "section42.spr", "section42.kyp", "theorem3.small_gain")


def required_claims(keys) -> tuple:
    """Claim keys that must be present given the keys found: either the Section 3 design
    claims or its failure claim."""
    section3 = ("assumption1.sector", "theorem1.lyapunov", "theorem1.kc", "theorem1.isps")
    return ALWAYS_REQUIRED + (("theorem1.design",) if "theorem1.design" in keys else section3)


def verify_certificate(cert: dict, required: Optional[tuple] = None) -> VerificationReport:
    """Recompute every claim of a loaded certificate (see :func:`load_certificate`).

    Parameters
    ----------
    cert : dict
        A certificate as returned by :func:`nmpnn_design.certificate.load_certificate`.
    required : tuple of str, optional
        Claim keys that must be present (default: :func:`required_claims`), so that
        deleting an inconvenient claim is detected.
    """
    checks = []
    try:
        spec = load_spec(cert["spec"])
    except NmpnnError as exc:
        return VerificationReport((ClaimCheck("spec", None, None, False, f"spec does not load: {exc}"),))
    recomputed_hash = plant_hash(spec.plant)
    checks.append(ClaimCheck("plant_hash", None, None, recomputed_hash == cert["plant_hash"],
                             "matches the spec's plant" if recomputed_hash == cert["plant_hash"]
                             else f"stored {cert['plant_hash'][:12]}… ≠ recomputed {recomputed_hash[:12]}…"))
    decoded, seen = {}, []
    for raw in cert["claims"]:
        key = raw.get("key")
        try:
            claim = {**raw, "numbers": decode(raw.get("numbers", {})),
                     "witness": decode(raw.get("witness"))}
        except (TamperedNumber, ValueError, TypeError, KeyError) as exc:
            checks.append(ClaimCheck(str(key), raw.get("holds"), None, False, f"malformed numbers: {exc}"))
            continue
        decoded[key] = claim
        seen.append(key)
    for key in seen:
        claim = decoded[key]
        checks.append(_check_claim(spec, key, claim, decoded))
    for key in (required if required is not None else required_claims(decoded)):
        if key not in decoded:
            checks.append(ClaimCheck(key, None, None, False, "claim missing from the certificate"))
    if len(seen) != len(set(seen)):
        checks.append(ClaimCheck("claims", None, None, False, "duplicate claim keys"))
    return VerificationReport(tuple(checks))


def _check_claim(spec, key, claim, decoded) -> ClaimCheck:
    stored = claim.get("holds")
    verifier: Optional[Callable] = VERIFIERS.get(key)
    if verifier is None:
        return ClaimCheck(key, stored, None, False, "no verifier for this claim key")
    try:
        holds, message = verifier(spec, claim, decoded)
    except _Mismatch as exc:
        return ClaimCheck(key, stored, None, False, str(exc))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        return ClaimCheck(key, stored, None, False, f"malformed claim: {type(exc).__name__}: {exc}")
    if holds != stored:
        return ClaimCheck(key, stored, holds, False, f"verdict differs: {message}")
    return ClaimCheck(key, stored, holds, True, message)
