"""Theorem 3: the small-gain condition (56) for the interconnection of Σ_η and the error
dynamics, from the ISPS constants (12) and the KYP bound (49)."""

from __future__ import annotations

from ..smallgain import error_dynamics_bound, small_gain_condition
from .base import ClaimDef, Mismatch, Number, same_array
from .error_dynamics import KYP, ErrorDynamicsStructure, Theorem2
from .internal import ISPS

__all__ = ["SmallGain"]

#: The constants of (54)–(56), in the order of :class:`~nmpnn_design.smallgain.SmallGainResult`.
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

    def verify(self, spec, claim, earlier):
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
