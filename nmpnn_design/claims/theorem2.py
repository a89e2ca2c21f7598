"""Claims of Section 4.2 and Theorem 2: the error dynamics (27)–(32), the exact SPR test of
Ḡ = G·T, the KYP certificate (33)–(34), and Theorem 2's conclusion."""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from ..error_dynamics.linear import companion_realization, error_dynamics_from_spec
from ..error_dynamics.polynomials import poly_floats
from ..error_dynamics.spr.decision import spr_test
from ..error_dynamics.spr.kyp import kyp_certificate
from ..model.spec import ROBUST_CONSTANTS
from ..proofs.exact import prove_positive_definite
from .assumptions import Contraction, InputSign
from .base import ClaimDef, Mismatch, Number, same_array, same_witness

__all__ = ["AdaptiveLaw", "ErrorDynamicsStructure", "KYP", "SPR", "Theorem2"]


def _spr_witness(result):
    return None if result.witness_omega is None else {"omega": result.witness_omega, "re_G": result.re_at_witness}


class ErrorDynamicsStructure(ClaimDef):
    """Section 4.2: G(s) (27), ρ (28), the degree rule (29), Ḡ = G·T (31) and the conditions on
    the compensators and T(s), every one decided exactly from the spec."""

    key = "section42.error_dynamics"
    title = "Sec. 4.2: error dynamics (27)-(32)"
    numbers = (Number("closed_loop", "(deg,)", "s^r D_L + N_L, highest power first"),
               Number("G_num", "(deg,)"), Number("G_den", "(deg,)"),
               Number("Gbar_num", "(p,)"), Number("Gbar_den", "(p + 1,)"),
               Number("G_ad_dc", description="G_ad(0)"),
               Number("G_inf", nonnegative=True, description="inf_ω |G_ad(jω)| (eq. 49)"),
               Number("Tinv_hinf", nonnegative=True, description="‖T⁻¹‖_∞"),
               Number("rho", integer=True, description="relative degree of G (28)"),
               Number("p", integer=True, description="order of Ḡ (31)"))
    witness = "root: a root of s^r D_L + N_L with Re ≥ 0"
    method = "exact (rational polynomial arithmetic and Sturm sequences)"

    def compute(self, design):
        ed = design.error_dynamics
        checks = ed.checks()
        failed = [name for name, ok in checks.items() if not ok]
        return self.make(holds=not failed, method="exact",
                         reason=("all hold: " + ", ".join(checks)) if not failed else "fails: " + ", ".join(failed),
                         numbers=_numbers(ed),
                         witness=None if ed.closed_loop.witness_root is None else {"root": ed.closed_loop.witness_root},
                         details={"checks": checks, "error_dynamics": ed})

    def verify(self, spec, claim, earlier, memo):
        ed = error_dynamics_from_spec(spec)
        for name, value in _numbers(ed).items():
            same_array(name, claim.numbers[name], value)
        same_witness(claim.witness, None if ed.closed_loop.witness_root is None else
                     {"root": ed.closed_loop.witness_root})
        checks = ed.checks()
        failed = [name for name, ok in checks.items() if not ok]
        return not failed, "exact", "rebuilt exactly from the spec" + (f"; fails: {', '.join(failed)}" if failed else "")


def _numbers(ed) -> dict:
    return {"closed_loop": poly_floats(ed.closed_loop_poly), "G_num": poly_floats(ed.G.num),
            "G_den": poly_floats(ed.G.den), "Gbar_num": poly_floats(ed.Gbar.num),
            "Gbar_den": poly_floats(ed.Gbar.den), "G_ad_dc": ed.gad_dc, "G_inf": ed.G_inf,
            "Tinv_hinf": ed.filter.hinf_norm, "rho": ed.rho, "p": ed.p}


class SPR(ClaimDef):
    """Section 4.2: Ḡ(s) is strictly positive real, decided exactly on the exact Ḡ."""

    key = "section42.spr"
    title = "Sec. 4.2: Gbar strictly positive real"
    numbers = (Number("margin", nonfinite=True, description="weighted SPR margin (negative when SPR fails)"),
               Number("limit_at_infinity", nonfinite=True, description="lim ω² Re Ḡ(jω) as ω → ∞"))
    witness = "omega, re_G: a frequency with Re Ḡ(jω) ≤ 0 and the value there"
    method = "exact (Sturm counting on the exact real part)"

    def compute(self, design):
        spr = design.spr
        return self.make(holds=spr.holds, method="exact", reason=spr.reason,
                         numbers={"margin": spr.margin, "limit_at_infinity": spr.limit_at_infinity},
                         witness=_spr_witness(spr), details={"result": spr})

    def verify(self, spec, claim, earlier, memo):
        result = spr_test(error_dynamics_from_spec(spec).Gbar)
        same_array("margin", claim.numbers["margin"], result.margin, rtol=1e-7)
        same_array("limit_at_infinity", claim.numbers["limit_at_infinity"], result.limit_at_infinity)
        same_witness(claim.witness, _spr_witness(result), rtol=1e-7)
        return result.holds, "exact", result.reason


class KYP(ClaimDef):
    """Eqs. (33)–(34): P = Pᵀ ≻ 0 with A_clᵀP + PA_cl = −Q, Q ≻ 0, and P b_cl = c_cl."""

    key = "section42.kyp"
    title = "Eqs. (33)-(34): KYP certificate P, Q"
    numbers = (Number("P", "(p, p)", optional=True), Number("Q", "(p, p)", optional=True),
               Number("A", "(p, p)", optional=True, description="A_cl of the realisation (companion form)"),
               Number("b", "(p,)", optional=True), Number("c", "(p,)", optional=True),
               Number("decay_rate", optional=True, description="min Re λ(P⁻¹Q)"))
    witness = "omega, re_G: the exact SPR test's witness when no P can exist"
    method = "exact (P projected exactly onto P b = c, then rational LDLᵀ of P and Q)"

    def compute(self, design):
        kyp, spr = design.kyp, design.spr
        certified = kyp.status == "certified"
        numbers = ({"P": kyp.P, "Q": kyp.Q, "A": kyp.A, "b": kyp.b, "c": kyp.c, "decay_rate": kyp.decay_rate}
                   if certified else {})
        # without a certificate: no P can exist when the exact test says "not SPR" (KYP lemma), else
        # undecided (SPR, but the LMI found no well-conditioned P)
        holds = True if certified else (False if spr.holds is False else None)
        reason = (kyp.reason if holds is not False else
                  f"no P can exist (KYP lemma): {spr.reason} (exact test); the LMI agrees: {kyp.reason}")
        return self.make(holds=holds, method="exact" if holds is not None else "numeric", reason=reason,
                         numbers=numbers, witness=None if certified else _spr_witness(spr), details={"result": kyp})

    def verify(self, spec, claim, earlier, memo):
        frequency = spr_test(error_dynamics_from_spec(spec).Gbar)
        n = claim.numbers
        if "P" not in n:
            same_witness(claim.witness, _spr_witness(frequency), rtol=1e-7)
            if frequency.holds:
                found = kyp_certificate(frequency.G, frequency=frequency)      # the design's procedure
                if found.status == "certified":
                    raise Mismatch("no KYP certificate stored, but the design's procedure finds one and proves it "
                                   "exactly: it cannot be stored as undecided")
                return None, "numeric", ("Ḡ is SPR, so a certificate exists, but the design's procedure finds none "
                                         f"here either ({found.reason})")
            return False, "exact", f"no P can exist (KYP lemma): {frequency.reason}"
        real = companion_realization(frequency.G)
        for name in ("A", "b", "c"):
            same_array(name, n[name], getattr(real, name), rtol=0, atol=0)
        A = [[Fraction(x) for x in row] for row in real.A_exact]
        b = [Fraction(x) for x in real.b_exact]
        c = [Fraction(x) for x in real.c_exact]
        P = [[Fraction(float(x)) for x in row] for row in np.asarray(n["P"], float)]
        dim = len(b)
        if any(P[i][j] != P[j][i] for i in range(dim) for j in range(dim)):
            raise Mismatch("P is not symmetric")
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

        p_ok, p_piv, _ = prove_positive_definite(P)
        q_ok, q_piv, _ = prove_positive_definite(Q)
        return (p_ok and q_ok), "exact", (f"P b = c after exact projection; exact LDLᵀ: P ≻ 0 {p_ok} (min pivot "
                                 f"{p_piv:.3g}), Q ≻ 0 {q_ok} (min pivot {q_piv:.3g}); exact test: SPR "
                                 f"{frequency.holds}")


class AdaptiveLaw(ClaimDef):
    """Sec. 4.3: the adaptive laws are the paper's (47), the law Theorem 2's proof is about.

    A robust modification (``[nn] robust`` = ``"sigma"``, ``"e-mod"``, ``"projection"``, or a ``dead_zone``;
    :class:`~nmpnn_design.controller.nn.RobustAdaptation`) is beyond the paper: no theorem of the paper covers it,
    so this hypothesis fails, Theorems 2 and 3 are not concluded, and what is said about the closed loop rests on
    the toolbox's own claims (local stability, the simulation evidence and the long runs)."""

    key = "section43.adaptive_law"
    title = "Sec. 4.3: the adaptive laws are (47)"
    witness = "the modification beyond the paper: its nonzero constants (sigma, nu, bound_w, bound_V, bound_phi, dead_zone)"
    method = "exact (read from the spec)"

    def compute(self, design):
        return self._from(design.spec)

    def verify(self, spec, claim, earlier, memo):
        fresh = self._from(spec)
        same_witness(claim.witness, fresh.witness)
        return fresh.holds, "exact", fresh.reason

    def _from(self, spec):
        from ..controller.nn import RobustAdaptation

        robust = RobustAdaptation(spec.nn)
        if robust.is_paper:
            return self.make(holds=True, method="exact", reason="the laws (47) (no robust modification)")
        constants = {name: float(getattr(spec.nn, name)) for names in ROBUST_CONSTANTS.values() for name in names
                     if getattr(spec.nn, name)}
        if spec.nn.dead_zone:
            constants["dead_zone"] = float(spec.nn.dead_zone)
        law = {"none": "(47)", "sigma": "σ-modification", "e-mod": "e-modification",
               "projection": "projection"}[robust.law] + (" with a dead zone" if spec.nn.dead_zone else "")
        return self.make(holds=False, method="exact", witness=constants,
                         reason=f"{law} ({', '.join(f'{k} = {v:g}' for k, v in constants.items())}): beyond the "
                                "paper, whose Theorem 2 is proved for (47) only; the closed loop's verdicts rest on the "
                                "toolbox's own claims")


class Theorem2(ClaimDef):
    """Theorem 2's conclusion: with the adaptation laws (47), ẽ → 0, e → 0 and the NN weights stay
    bounded — as the paper's proof concludes from its hypotheses.

    The claim holds exactly when its hypotheses hold; the toolbox does not re-derive the paper's
    proof, whose gaps are recorded in ``docs/errata.md`` (errata 8 and 9).
    """

    key = "theorem2.tracking"
    title = "Theorem 2: tracking error -> 0, weights bounded"
    kind = "conclusion"
    hypotheses = (InputSign.key, Contraction.key, ErrorDynamicsStructure.key, SPR.key, KYP.key, AdaptiveLaw.key)
    method = "the weakest method of its hypotheses"

    def compute(self, design):
        return self.make(holds=True, method="exact",
                         reason="the conclusion of the paper's proof, given its hypotheses (the proof is "
                                "not re-derived; errata 8, 9)")

    def verify(self, spec, claim, earlier, memo):
        return True, "exact", "follows from its hypotheses by the paper's Theorem 2"
