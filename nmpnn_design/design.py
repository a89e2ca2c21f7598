"""Run every design step and every check of a spec, claim by claim.

This is the pipeline behind ``nmpnn-design example`` and ``nmpnn-design
design``: spec → plant → designs → checks.  Each check becomes a
:class:`Claim` with a verdict (``holds`` True / False / None = undecided),
the method that decided it (``exact``, ``proved``, ``sampled``, ``numeric``),
a one-line summary and the full result as a dict.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from . import __version__
from .contraction import check_spec_contraction
from .errors import AssumptionError
from .internal import design_internal
from .linear import error_dynamics_from_spec, poly_floats
from .smallgain import check_small_gain
from .spr import kyp_certificate, spr_test
from .results import to_jsonable
from .spec import DesignSpec


@dataclass(frozen=True)
class Claim:
    """One hypothesis of the paper checked for one design.

    Attributes
    ----------
    key : str
        Stable identifier (``"assumption2.input_sign"``), used by the verifier.
    holds : bool or None
        The verdict; None is *undecided*.
    method : str
        ``exact``, ``proved``, ``sampled`` or ``numeric``.
    numbers : dict
        The publishable numbers of the claim (floats or arrays), stored
        losslessly in certificates and re-checked by ``verify``.
    witness : dict or None
        The counterexample (or the point that decided the claim).
    details : dict
        The full result object as a dict (diagnostics, not re-checked).
    """

    key: str
    title: str
    holds: Optional[bool]
    method: str
    summary: str
    numbers: dict = field(default_factory=dict)
    witness: Optional[dict] = None
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"key": self.key, "title": self.title, "holds": self.holds, "method": self.method,
                "summary": self.summary, "numbers": to_jsonable(self.numbers),
                "witness": to_jsonable(self.witness), "details": to_jsonable(self.details)}


@dataclass(frozen=True)
class DesignReport:
    """All claims of one design, in pipeline order."""

    spec_name: str
    claims: tuple

    def to_dict(self) -> dict:
        return {"spec": self.spec_name, "toolbox_version": __version__,
                "claims": [c.to_dict() for c in self.claims]}

    def table(self) -> str:
        """A fixed-width verdict table for the terminal."""
        rows = [("claim", "verdict", "method", "summary")]
        for c in self.claims:
            verdict = {True: "holds", False: "FAILS", None: "undecided"}[c.holds]
            rows.append((c.title, verdict, c.method, c.summary))
        widths = [max(len(r[i]) for r in rows) for i in range(3)]
        lines = []
        for i, r in enumerate(rows):
            lines.append("  ".join(r[j].ljust(widths[j]) for j in range(3)) + "  " + r[3])
            if i == 0:
                lines.append("-" * (sum(widths) + 6 + 7))
        return "\n".join(lines)


class DesignContext:
    """The designs of one spec, each computed once and shared by the stages that need it."""

    def __init__(self, spec: DesignSpec):
        self.spec = spec

    @cached_property
    def internal(self):
        """:func:`~nmpnn_design.internal.design_internal`, or the AssumptionError it raised."""
        try:
            return design_internal(self.spec)
        except AssumptionError as exc:
            return exc

    @cached_property
    def error_dynamics(self):
        return error_dynamics_from_spec(self.spec)

    @cached_property
    def spr(self):
        ed = self.error_dynamics
        return spr_test(poly_floats(ed.Gbar.num), poly_floats(ed.Gbar.den))

    @cached_property
    def kyp(self):
        ed = self.error_dynamics
        return kyp_certificate(poly_floats(ed.Gbar.num), poly_floats(ed.Gbar.den), frequency=self.spr)


def _plant_claims(spec: DesignSpec, ctx: DesignContext) -> list:
    plant = spec.plant
    stab = plant.stabilizability
    sign = plant.check_input_sign(spec.sets.full)
    return [
        Claim("assumption1.stabilizability", "Assumption 1: (F, g) stabilizable", stab.holds,
              "numeric", stab.reason, numbers={"F": plant.F, "g": plant.g},
              witness=None if stab.witness is None else {"eigenvalue": stab.witness},
              details=stab.to_dict()),
        Claim("assumption2.input_sign", "Assumption 2: sign of db/du", sign.holds, sign.method,
              sign.reason, numbers={"min_abs_value": sign.min_abs_value, "sign": sign.sign},
              witness=sign.witness, details=sign.to_dict()),
    ]


def _contraction_claims(spec: DesignSpec, ctx: DesignContext) -> list:
    result = check_spec_contraction(spec)
    numbers = {name: value for name, value in (("sign_margin", result.sign_margin),
                                               ("ratio_margin", result.ratio_margin),
                                               ("contraction_bound", result.contraction_bound))
               if value is not None}
    method = "proved" if result.holds is not None else "undecided"
    return [Claim("assumption3.contraction", "Assumption 3: contraction (23)", result.holds, method,
                  result.reason, numbers=numbers, witness=result.witness, details=result.to_dict())]


def _internal_claims(spec: DesignSpec, ctx: DesignContext) -> list:
    """Section 3: sector bound (2), P1/Q1 of (7), k_c against (13), ISPS certificate."""
    des = ctx.internal
    if isinstance(des, AssumptionError):
        exc = des
        return [Claim("theorem1.design", "Theorem 1: Section 3 design", False, "numeric", str(exc),
                      numbers={}, details={"parameter": exc.parameter})]
    sector, lyap, bound, choice, cert = des.sector, des.lyapunov, des.kc_bound, des.kc_choice, des.isps
    sector_holds = {"proved": sector.assumption1, "refuted": False}.get(sector.method)
    claims = [
        Claim("assumption1.sector", "Sector bound (2), c1 < ||g||", sector_holds, sector.method,
              sector.reason, numbers={"c0": sector.c0, "c1": sector.c1, "c2": sector.c2,
                                      "c_lp": np.array(sector.c_lp), "inflation": sector.inflation,
                                      "c0_bump": sector.c0_bump, "n_samples": sector.n_samples,
                                      "g_norm": sector.g_norm}, details=sector.to_dict()),
        Claim("theorem1.lyapunov", "Eq. (7): P1, Q1 positive definite", lyap.feasible and lyap.exact_pd,
              "exact", lyap.reason, numbers={"k": des.k, "P1": des.P1, "Q1": des.Q1},
              details=lyap.to_dict()),
        Claim("theorem1.kc", "Eq. (13): k_c admissible", choice.admissible, "exact", choice.reason,
              numbers={"k_c": des.k_c, "kappa": des.kappa, "beta1": des.beta1, "beta2": des.beta2,
                       "kc_lower_bound": bound.lower if bound.lower is not None else float("nan"),
                       "kc_lower_bound_paper": bound.paper_lower},
              details={"kc_bound": bound.to_dict(), "kc_choice": choice.to_dict()}),
    ]
    isps_numbers = {"a": cert.a, "b": cert.b, "d": cert.d, "e_lower": cert.e_range[0],
                    "e_upper": cert.e_range[1], "level_ultimate": cert.level_ultimate,
                    "tolerable_error": cert.tolerable_error} if cert.holds else {}
    isps_numbers["linearization_eigenvalues"] = cert.linearization_eigenvalues
    method = cert.method if cert.holds else "numeric"
    claims.append(Claim("theorem1.isps", "Theorem 1: ISPS certificate", cert.holds, method, cert.reason,
                        numbers=isps_numbers, details=cert.to_dict()))
    return claims


def _error_dynamics_claims(spec: DesignSpec, ctx: DesignContext) -> list:
    """Section 4.2: structure of the error dynamics, exact SPR test of Ḡ, KYP certificate."""
    ed = ctx.error_dynamics
    structure = {"s^r D_L + N_L Hurwitz": ed.closed_loop.is_hurwitz, "complete": ed.complete,
                 "deg N_ad <= deg D_L": ed.deg_nad_le_deg_dl, "G_ad(0) != 0": ed.gad_dc_nonzero,
                 "D_ad Hurwitz": ed.gad_hurwitz.is_hurwitz, "degree rule (29)": ed.degree_rule_holds,
                 "|T^-1|_inf <= 1": ed.filter.hinf_holds,
                 "T^-1 step without overshoot": ed.filter.no_overshoot == "holds"}
    failed = [name for name, ok in structure.items() if not ok]
    gbar_num, gbar_den = poly_floats(ed.Gbar.num), poly_floats(ed.Gbar.den)
    claims = [Claim("section42.error_dynamics", "Sec. 4.2: error dynamics (27)-(32)", not failed, "exact",
                    "all hold: " + ", ".join(structure) if not failed else "fails: " + ", ".join(failed),
                    numbers={"closed_loop": poly_floats(ed.closed_loop_poly), "G_num": poly_floats(ed.G.num),
                             "G_den": poly_floats(ed.G.den), "Gbar_num": gbar_num,
                             "Gbar_den": gbar_den, "G_ad_dc": ed.gad_dc, "G_inf": ed.G_inf,
                             "Tinv_hinf": ed.filter.hinf_norm, "rho": ed.rho, "p": ed.p},
                    witness=None if ed.closed_loop.witness_root is None
                    else {"root": ed.closed_loop.witness_root},
                    details={"checks": structure, "error_dynamics": ed.to_dict()})]
    spr = ctx.spr
    witness = None if spr.witness_omega is None else {"omega": spr.witness_omega,
                                                      "re_G": spr.re_at_witness}
    claims.append(Claim("section42.spr", "Sec. 4.2: Gbar strictly positive real", spr.is_spr, "exact",
                        spr.reason, numbers={"margin": spr.margin, "limit_at_infinity": spr.limit_at_infinity},
                        witness=witness, details=spr.to_dict()))
    kyp = ctx.kyp
    numbers = ({"P": kyp.P, "Q": kyp.Q, "A": kyp.A, "b": kyp.b, "c": kyp.c, "decay_rate": kyp.decay_rate}
               if kyp.status == "certified" else {})
    claims.append(Claim("section42.kyp", "Eqs. (33)-(34): KYP certificate P, Q",
                        {"certified": True, "infeasible": False}.get(kyp.status),
                        "exact" if kyp.status == "certified" else "numeric", kyp.reason, numbers=numbers,
                        witness=witness if kyp.status != "certified" else None, details=kyp.to_dict()))
    return claims


def _small_gain_claims(spec: DesignSpec, ctx: DesignContext) -> list:
    """Theorem 3, eq. (56), from the ISPS certificate and the KYP bound (49)."""
    if isinstance(ctx.internal, AssumptionError):
        return [Claim("theorem3.small_gain", "Theorem 3: small gain (56)", None, "numeric",
                      f"cannot be applied: no Section 3 design ({ctx.internal})")]
    result = check_small_gain(spec, internal=ctx.internal, kyp=ctx.kyp, error_dynamics=ctx.error_dynamics)
    numbers = {name: getattr(result, name) for name in ("k11", "gamma11", "gamma12", "k21", "gamma21",
                                                         "ratio", "eps1", "eps2", "lhs")
               if getattr(result, name) is not None}
    return [Claim("theorem3.small_gain", "Theorem 3: small gain (56)", result.holds, "numeric",
                  result.reason, numbers=numbers, details=result.to_dict())]


#: The pipeline stages in order; each maps (spec, context) to a list of claims.
STAGES: tuple = (_plant_claims, _contraction_claims, _internal_claims, _error_dynamics_claims,
                 _small_gain_claims)


def run_design(spec: DesignSpec, stages: tuple = STAGES,
               progress: Optional[Callable[[str], None]] = None) -> DesignReport:
    """Run every stage on ``spec`` and collect the claims."""
    claims, ctx = [], DesignContext(spec)
    for stage in stages:
        if progress:
            progress(stage.__name__.strip("_"))
        claims.extend(stage(spec, ctx))
    return DesignReport(spec.name, tuple(claims))


def write_report(report: DesignReport, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report.to_dict(), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    return path
