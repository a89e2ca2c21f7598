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

import numpy as np

from .certificate import TamperedNumber, decode, plant_hash
from .contraction import check_spec_contraction, contraction_functions, spec_contraction_inputs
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


#: claim key -> verifier(spec, decoded claim, decoded claims by key) -> (holds, message)
VERIFIERS: dict = {
    "assumption1.stabilizability": _verify_stabilizability,
    "assumption2.input_sign": _verify_input_sign,
    "assumption3.contraction": _verify_contraction,
}


def verify_certificate(cert: dict, required: Optional[tuple] = None) -> VerificationReport:
    """Recompute every claim of a loaded certificate (see :func:`load_certificate`).

    Parameters
    ----------
    cert : dict
        A certificate as returned by :func:`nmpnn_design.certificate.load_certificate`.
    required : tuple of str, optional
        Claim keys that must be present (default: every key with a verifier), so that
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
    for key in (required if required is not None else tuple(VERIFIERS)):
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
