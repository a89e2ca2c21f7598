"""Claims on the plant and the model: the model is finite on the operating set (a precondition of
every check), Assumption 1 (stabilizability), Assumption 2 (sign of ∂b/∂u) and Assumption 3
(contraction condition (23))."""

from __future__ import annotations

import numpy as np

from ..model.contraction import check_contraction, contraction_functions, spec_contraction_inputs
from ..model.plant import check_stabilizability
from ..proofs.prover import PROOF_BOXES, prove
from .base import (
    SEARCH_BOXES,
    ClaimDef,
    Mismatch,
    Number,
    replay,
    same_array,
    same_witness,
    undecided_search,
    violated_at,
    within_margin,
    witness_point,
)

__all__ = ["Contraction", "InputSign", "ModelFinite", "Stabilizability"]


class ModelFinite(ClaimDef):
    """The model expressions (b, f_η or Δη, b̂, b̂⁻¹) and their first derivatives are finite on the
    operating set (:func:`~nmpnn_design.model.validity.check_model_validity`): every other check evaluates
    them there.  A spec that fails it does not load, so a certificate holds or leaves it undecided."""

    key = "model.finite"
    title = "Model finite on the operating set"
    numbers = (Number("n_expressions", integer=True, nonnegative=True, description="model expressions checked"),
               Number("n_boxes", integer=True, nonnegative=True, description="interval evaluations of the proof"))
    method = ("proved (interval enclosures of every expression and its gradient on a cover of the box); "
              "re-run by verify when the spec is loaded")

    def compute(self, design):
        return self._claim(design.spec.validity)

    def _claim(self, validity):
        return self.make(holds=validity.holds, method=validity.method, reason=validity.reason,
                         numbers={"n_expressions": len(validity.expressions), "n_boxes": validity.n_boxes},
                         details={"result": validity})

    def verify(self, spec, claim, earlier, memo):
        fresh = self._claim(spec.validity)       # re-run by load_spec, which raises when it fails
        same_array("n_expressions", claim.numbers["n_expressions"], fresh.numbers["n_expressions"], rtol=0)
        # the budget is a count of boxes (validity.DEFAULT_MAX_BOXES), so the count is the same on every machine
        same_array("n_boxes", claim.numbers["n_boxes"], fresh.numbers["n_boxes"], rtol=0)
        return fresh.holds, fresh.method, fresh.reason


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
                         numbers={"F": plant.F, "g": plant.g}, witness=stab.witness, details={"result": stab})

    def verify(self, spec, claim, earlier, memo):
        same_array("F", claim.numbers["F"], spec.plant.F, rtol=0)
        same_array("g", claim.numbers["g"], spec.plant.g, rtol=0)
        result = check_stabilizability(claim.numbers["F"], claim.numbers["g"])
        same_witness(claim.witness, result.witness)
        return result.holds, "numeric", result.reason


def _db_du_at(plant, box, point) -> float:
    """∂b/∂u at a point of ``box`` (axes z.., η.., u), in plain floating point."""
    values = dict(zip(box.names, point))
    return float(plant.db_du_function([values[n] for n in plant.symbols.z_names],
                                      [values[n] for n in plant.symbols.eta_names], values["u"]))


def _sign_witness_method(plant, sign: int, point) -> str:
    """How a counterexample of Assumption 2 at ``point`` is established: ``proved`` when ball
    arithmetic confirms sign·∂b/∂u ≤ 0 (or ∂b/∂u = 0 when ``sign`` is 0), ``numeric`` when
    ∂b/∂u is not finite there, else ``sampled`` (plain floating point only)."""
    signs = (sign,) if sign != 0 else (1, -1)
    if all(violated_at(plant.signed_db_du_function(s), point) for s in signs):
        return "proved"
    return "sampled"


class InputSign(ClaimDef):
    """Assumption 2: ∂b/∂u is strictly of one sign on the operating box."""

    key = "assumption2.input_sign"
    title = "Assumption 2: sign of db/du"
    hypotheses = (ModelFinite.key,)
    numbers = (Number("sign", integer=True, description="+1 or −1: the sign of ∂b/∂u at the box centre "
                                                        "(0: it vanishes or is not finite)"),
               Number("min_abs_value", optional=True, nonnegative=True,
                      description="smallest sign·∂b/∂u at the deterministic sample points (when it holds)"),
               Number("proved_lower_bound", optional=True,
                      description="rigorous lower bound of sign·∂b/∂u on the box (when proved)"),
               Number("witness_value", optional=True, nonfinite=True, description="∂b/∂u at the witness"),
               SEARCH_BOXES)
    witness = "a point of the box (z, η, u) where ∂b/∂u is zero, of the other sign or not finite"
    proofs = ("signed_db_du",)
    method = ("proved (interval branch and bound) after sampling, or refuted by a witness confirmed in "
              "ball arithmetic; sampled when the proof is undecided (verify re-runs the search) or the witness is "
              "confirmed in floats only")

    def compute(self, design):
        sign, plant = design.input_sign, design.plant
        proofs = {}
        if sign.witness is not None:
            point = np.array([sign.witness[name] for name in plant.state_names + ("u",)])
            numbers = {"sign": sign.sign, "witness_value": sign.witness_value}
            method = "numeric" if not np.isfinite(sign.witness_value) else _sign_witness_method(
                plant, sign.sign, point)
        else:
            numbers = {"sign": sign.sign, "min_abs_value": sign.min_abs_value}
            method = sign.method
            if sign.holds and sign.method == "proved":
                numbers["proved_lower_bound"] = sign.proved_lower_bound
                proofs["signed_db_du"] = sign.proof.proof.to_dict()
            elif sign.proof is not None:          # the proof was undecided: the work done
                numbers["search_boxes"] = sign.proof.n_boxes
        return self.make(holds=sign.holds, method=method, reason=sign.reason, numbers=numbers,
                         witness=sign.witness, proofs=proofs, details={"result": sign})

    def verify(self, spec, claim, earlier, memo):
        plant, box = spec.plant, spec.sets.full.select(spec.plant.state_names + ("u",))
        n = claim.numbers
        if claim.witness is not None:
            point = witness_point(box, claim.witness)
            value = _db_du_at(plant, box, point)
            same_array("witness_value", n["witness_value"], value)
            if not np.isfinite(value):
                if n["sign"] != 0:
                    raise Mismatch(f"sign {n['sign']} stored for a plant whose ∂b/∂u is not finite")
                return False, "numeric", f"∂b/∂u = {value} is not finite at the witness"
        centre = _db_du_at(plant, box, box.center)
        if n["sign"] != int(np.sign(centre)):
            raise Mismatch(f"sign {n['sign']} is not the sign of ∂b/∂u = {centre:.6g} at the box centre")
        if claim.witness is not None:
            if n["sign"] * value > 0 or (n["sign"] == 0 and value != 0):
                raise Mismatch(f"witness is no counterexample: ∂b/∂u = {value:.6g}, sign {n['sign']} at the centre")
            return False, _sign_witness_method(plant, n["sign"], point), (
                f"∂b/∂u = {value:.6g} at the witness, against the sign {n['sign']} at the centre")
        if n["sign"] == 0:
            raise Mismatch("∂b/∂u vanishes at the box centre, but no witness is stored")
        sampled = plant.check_input_sign(box, prove=False)    # the deterministic sampling, no search
        same_array("min_abs_value", n["min_abs_value"], sampled.min_abs_value)
        if claim.method != "proved":
            if not sampled.holds:
                return sampled.holds, "sampled", sampled.reason
            search = plant.check_input_sign(box).proof            # the design's search, with its budget
            return True, "sampled", undecided_search("sign·∂b/∂u > 0 on the box", n, search.holds, search.n_boxes,
                                                     search.n_boxes, PROOF_BOXES)
        f = plant.signed_db_du_function(n["sign"])
        result = replay(claim, "signed_db_du", f, box, ">", 0.0)
        same_array("proved_lower_bound", n["proved_lower_bound"], result.min_margin)
        return True, "proved", f"sign·∂b/∂u > 0 on the box: {result.reason}"


class Contraction(ClaimDef):
    """Assumption 3: u_ad ↦ Δ is a contraction, decided as (23) on the box."""

    key = "assumption3.contraction"
    title = "Assumption 3: contraction (23)"
    hypotheses = (ModelFinite.key,)
    numbers = (Number("sign_margin", optional=True, description="rigorous lower bound of b_u·b̂_u"),
               Number("ratio_margin", optional=True, description="rigorous lower bound of 2|b̂_u| − |b_u|"),
               Number("factor_target", optional=True,
                      description="t of the proved |1 − b_u/b̂_u| < t (eq. 22)"),
               Number("contraction_bound", optional=True, nonnegative=True,
                      description="rigorous L ≥ sup |∂Δ/∂u_ad| on the box (eq. 22)"),
               Number("witness_db_du", optional=True, description="∂b/∂u at the witness"),
               Number("witness_dbhat_du", optional=True, description="∂b̂/∂u at the witness"),
               SEARCH_BOXES)
    witness = "a point of the box where (23) fails"
    proofs = ("sign", "ratio", "factor")
    method = ("proved (interval branch and bound; refuted by a witness confirmed in ball arithmetic); "
              "sampled when undecided (verify re-runs the search)")

    def compute(self, design):
        result = design.contraction
        numbers, proofs = {}, {}
        if result.witness is not None:
            numbers = {"witness_db_du": result.witness_values["db_du"],
                       "witness_dbhat_du": result.witness_values["dbhat_du"]}
        if result.holds is None:
            numbers = {"search_boxes": result.sign_condition.n_boxes + result.ratio_condition.n_boxes}
        if result.holds:
            numbers = {"sign_margin": result.sign_margin, "ratio_margin": result.ratio_margin}
            proofs = {"sign": result.sign_condition.proof.to_dict(),
                      "ratio": result.ratio_condition.proof.to_dict()}
            if result.contraction_bound is not None:
                numbers["factor_target"] = result.factor_condition.bound
                numbers["contraction_bound"] = result.contraction_bound
                proofs["factor"] = result.factor_condition.proof.to_dict()
        return self.make(holds=result.holds, method="proved" if result.holds is not None else "sampled",
                         reason=result.reason, numbers=numbers, witness=result.witness, proofs=proofs,
                         details={"result": result})

    def verify(self, spec, claim, earlier, memo):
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
            return False, "proved", f"(23) fails at the witness: min(b_u·b̂_u, 2|b̂_u| − |b_u|) = {value:.6g} ≤ 0"
        if "sign_margin" not in n:             # undecided: the design's search, re-run with its budget
            search = check_contraction(b, bhat, u, box)
            parts = (search.sign_condition, search.ratio_condition)
            decided_at = (max(p.n_boxes for p in parts) if search.holds else
                          min((p.n_boxes for p in parts if p.is_refuted), default=0))
            return None, "sampled", undecided_search("(23) on the box", n, search.holds, decided_at,
                                                     sum(p.n_boxes for p in parts), PROOF_BOXES)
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
        else:                                 # the design always tries (22): a proof it finds cannot be withheld
            factor = prove(functions["factor"], box, "<", 1.0, max_boxes=PROOF_BOXES)
            if factor.is_proved and within_margin(factor.n_boxes, PROOF_BOXES):
                raise Mismatch(f"no bound of (22) stored, but the design's proof of |∂Δ/∂u_ad| < 1 succeeds after "
                               f"{factor.n_boxes} boxes: it cannot be withheld")
            message += "; the bound of (22) is undecided here too"
        return True, "proved", message
