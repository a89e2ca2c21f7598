"""Claims on the plant and the model: Assumption 1 (stabilizability), Assumption 2 (sign of
∂b/∂u) and Assumption 3 (contraction condition (23))."""

from __future__ import annotations

import numpy as np

from ..contraction import contraction_functions, spec_contraction_inputs
from ..plant import check_stabilizability
from .base import (ClaimDef, Mismatch, Number, replay, same_array, same_witness, violated_at,
                   witness_point)

__all__ = ["Contraction", "InputSign", "Stabilizability"]


class Stabilizability(ClaimDef):
    """Assumption 1, first part: (F, g) is stabilizable (PBH test)."""

    key = "assumption1.stabilizability"
    title = "Assumption 1: (F, g) stabilizable"
    numbers = (Number("F", "(n_eta, n_eta)", "linear part of the internal dynamics (1)"),
               Number("g", "(n_eta,)", "input vector of the internal dynamics (1)"))
    witness = "eigenvalue: an eigenvalue of F with Re ≥ 0 that g cannot reach"
    method = "numeric (PBH rank test with a relative tolerance)"

    def compute(self, design):
        plant = design.plant
        stab = plant.stabilizability
        return self.make(holds=stab.holds, method="numeric", reason=stab.reason,
                         numbers={"F": plant.F, "g": plant.g},
                         witness=stab.witness,
                         details={"result": stab})

    def verify(self, spec, claim, earlier):
        same_array("F", claim.numbers["F"], spec.plant.F, rtol=0)
        same_array("g", claim.numbers["g"], spec.plant.g, rtol=0)
        result = check_stabilizability(claim.numbers["F"], claim.numbers["g"])
        same_witness(claim.witness, result.witness)
        return result.holds, result.reason


class InputSign(ClaimDef):
    """Assumption 2: ∂b/∂u is strictly of one sign on the operating box."""

    key = "assumption2.input_sign"
    title = "Assumption 2: sign of db/du"
    numbers = (Number("sign", integer=True, description="+1 or −1: the sign of ∂b/∂u at the box centre"),
               Number("min_abs_value", description="smallest |∂b/∂u| at the evaluated points"),
               Number("proved_lower_bound", optional=True,
                      description="rigorous lower bound of sign·∂b/∂u on the box (when proved)"),
               Number("witness_value", optional=True, description="∂b/∂u at the witness"))
    witness = "a point of the box (z, η, u) where ∂b/∂u is zero or of the other sign"
    proofs = ("signed_db_du",)
    method = ("proved (interval branch and bound) after sampling, or refuted by a witness confirmed in "
              "ball arithmetic; sampled when the proof is undecided")

    def compute(self, design):
        sign = design.input_sign
        numbers = {"sign": sign.sign, "min_abs_value": sign.min_abs_value}
        if sign.witness is not None:
            numbers["witness_value"] = sign.witness_value
        proofs = {}
        if sign.holds and sign.method == "proved":
            numbers["proved_lower_bound"] = sign.proved_lower_bound
            proofs["signed_db_du"] = sign.proof.proof.to_dict()
        return self.make(holds=sign.holds, method=sign.method, reason=sign.reason,
                         numbers=numbers, witness=sign.witness, proofs=proofs, details={"result": sign})

    def verify(self, spec, claim, earlier):
        plant, box = spec.plant, spec.sets.full.select(spec.plant.state_names + ("u",))
        n = claim.numbers
        if claim.witness is not None:
            point = witness_point(box, claim.witness)
            value = _db_du_at(plant, box, point)
            same_array("witness_value", n["witness_value"], value)
            if not np.isfinite(value):
                if n["sign"] != 0:
                    raise Mismatch(f"sign {n['sign']} stored for a plant whose ∂b/∂u is not finite")
                return False, f"∂b/∂u = {value} is not finite at the witness"
        centre = _db_du_at(plant, box, box.center)
        if n["sign"] != int(np.sign(centre)):
            raise Mismatch(f"sign {n['sign']} is not the sign of ∂b/∂u = {centre:.6g} at the box centre")
        if claim.witness is not None:
            if n["sign"] != 0 and not violated_at(plant.signed_db_du_function(n["sign"]), point):
                raise Mismatch(f"witness is no counterexample: ∂b/∂u = {value:.6g} has the sign {n['sign']}")
            return False, f"∂b/∂u = {value:.6g} at the witness, against the sign {n['sign']} at the centre"
        if n["sign"] == 0:
            raise Mismatch("∂b/∂u vanishes at the box centre, but no witness is stored")
        if claim.method != "proved":                 # re-run the deterministic sampling, no search
            sampled = plant.check_input_sign(box, prove=False)
            same_array("min_abs_value", n["min_abs_value"], sampled.min_abs_value)
            return sampled.holds, sampled.reason
        f = plant.signed_db_du_function(n["sign"])
        result = replay(claim, "signed_db_du", f, box, ">", 0.0)
        same_array("proved_lower_bound", n["proved_lower_bound"], result.min_margin)
        return True, f"sign·∂b/∂u > 0 on the box: {result.reason}"


def _db_du_at(plant, box, point) -> float:
    """∂b/∂u at a point of ``box`` (axes z.., η.., u), in plain floating point."""
    values = dict(zip(box.names, point))
    return float(plant.db_du_function([values[n] for n in plant.symbols.z_names],
                                      [values[n] for n in plant.symbols.eta_names], values["u"]))


class Contraction(ClaimDef):
    """Assumption 3: u_ad ↦ Δ is a contraction, decided as (23) on the box."""

    key = "assumption3.contraction"
    title = "Assumption 3: contraction (23)"
    numbers = (Number("sign_margin", optional=True, description="rigorous lower bound of b_u·b̂_u"),
               Number("ratio_margin", optional=True, description="rigorous lower bound of 2|b̂_u| − |b_u|"),
               Number("factor_target", optional=True,
                      description="t of the proved |1 − b_u/b̂_u| < t (eq. 22)"),
               Number("contraction_bound", optional=True,
                      description="rigorous L ≥ sup |∂Δ/∂u_ad| on the box (eq. 22)"),
               Number("witness_db_du", optional=True, description="∂b/∂u at the witness"),
               Number("witness_dbhat_du", optional=True, description="∂b̂/∂u at the witness"))
    witness = "a point of the box where (23) fails"
    proofs = ("sign", "ratio", "factor")
    method = "proved (interval branch and bound); refuted by a witness, confirmed in ball arithmetic"

    def compute(self, design):
        result = design.contraction
        numbers, proofs = {}, {}
        if result.witness is not None:
            numbers = {"witness_db_du": result.witness_values["db_du"],
                       "witness_dbhat_du": result.witness_values["dbhat_du"]}
        if result.holds:
            numbers = {"sign_margin": result.sign_margin, "ratio_margin": result.ratio_margin}
            proofs = {"sign": result.sign_condition.proof.to_dict(),
                      "ratio": result.ratio_condition.proof.to_dict()}
            if result.contraction_bound is not None:
                numbers["factor_target"] = result.factor_condition.bound
                numbers["contraction_bound"] = result.contraction_bound
                proofs["factor"] = result.factor_condition.proof.to_dict()
        return self.make(holds=result.holds, method=result.method if result.holds is not None else "sampled",
                         reason=result.reason, numbers=numbers, witness=result.witness, proofs=proofs,
                         details={"result": result})

    def verify(self, spec, claim, earlier):
        b, bhat, u, box = spec_contraction_inputs(spec)
        functions = contraction_functions(b, bhat, u, box)
        n = claim.numbers
        if claim.witness is not None:
            point = witness_point(box, claim.witness)
            b_u, bhat_u, _ = (float(v) for v in functions["values"](*point))
            same_array("witness_db_du", n["witness_db_du"], b_u)
            same_array("witness_dbhat_du", n["witness_dbhat_du"], bhat_u)
            value = float(functions["combined"](*point))
            if not violated_at(functions["combined"], point):
                raise Mismatch(f"witness does not violate (23) rigorously: min(b_u·b̂_u, 2|b̂_u| − |b_u|) = "
                               f"{value:.6g}")
            return False, f"(23) fails at the witness: min(b_u·b̂_u, 2|b̂_u| − |b_u|) = {value:.6g} ≤ 0"
        if "sign_margin" not in n:
            return None, "undecided: no proof and no witness stored"
        sign = replay(claim, "sign", functions["sign"], box, ">", 0.0)
        ratio = replay(claim, "ratio", functions["ratio"], box, ">", 0.0)
        same_array("sign_margin", n["sign_margin"], sign.min_margin)
        same_array("ratio_margin", n["ratio_margin"], ratio.min_margin)
        message = f"b_u·b̂_u > 0 and 2|b̂_u| − |b_u| > 0 on the box ({sign.n_leaves} + {ratio.n_leaves} leaves)"
        if "contraction_bound" in n:
            factor = replay(claim, "factor", functions["factor"], box, "<", n["factor_target"])
            same_array("contraction_bound", n["contraction_bound"],
                       np.nextafter(n["factor_target"] - factor.min_margin, np.inf))
            message += f"; |∂Δ/∂u_ad| ≤ {n['contraction_bound']:.6g}"
        return True, message
