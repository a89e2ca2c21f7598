"""Independent re-verification of a certificate (``nmpnn-design verify``).

Nothing in the file is trusted: the spec is re-parsed, the plant rebuilt and its hash compared,
the dependency graph compared with the registry's, and every claim re-decided by its own
``verify`` (:mod:`nmpnn_design.claims`) from the numbers stored in the file — residuals,
eigenvalues, exact tests, stored branch-and-bound proofs replayed leaf by leaf (no search, no
time budget), and the deterministic convex programs of Section 3 (the sector LP, eq. (7))
re-solved so that the stored design is the spec's.  The hypothesis logic is applied to the
stored verdicts of the hypotheses, so a claim that holds while one of its hypotheses fails is
wrong.  A claim is *confirmed* when the recomputed verdict equals the stored one and every
stored number agrees.  A correctly failing claim is confirmed: verify checks honesty, not success.

An exception that is not a :class:`~nmpnn_design.claims.Mismatch` (nor a malformed number)
inside a verifier is a bug of the toolbox, reported as an *internal error* (CLI exit code 3),
never as a wrong certificate.
"""

from __future__ import annotations

import dataclasses
import traceback
from dataclasses import dataclass
from typing import Optional

from ..controller.limits import estimate
from ..core import schema as _schema
from ..core.errors import CertificateError, InputError, NmpnnError
from ..core.format import printable
from ..core.memo import Memo
from ..core.validate import OVERRIDE_FLAG
from ..model.spec import load_spec
from .base import StoredClaims, StoredNumbers, StoredProofs
from .certificate import (
    CLAIM_FIELDS,
    MAX_PROOF_NODES_TOTAL,
    REQUIRED_FIELDS,
    TamperedNumber,
    certificate_schema,
    decode,
    plant_hash,
)
from .registry import REGISTRY, Claim, Mismatch, conclude, conclusion, graph
from .theorem3 import closed_loop_runs

__all__ = ["OUTCOMES", "ClaimCheck", "VerificationReport", "check_verification_size",
           "verify_certificate"]

#: Outcomes of a check: the stored claim is confirmed, it is wrong, or the verifier itself failed.
OUTCOMES = ("confirmed", "wrong", "internal_error")

#: Checks of the file itself rather than of a claim of the paper.
INTEGRITY_CHECKS = ("schema", "spec", "plant_hash", "graph", "claims", "conclusion")


@dataclass(frozen=True, kw_only=True)
class ClaimCheck:
    """Outcome of re-checking one claim (or one integrity check of the file)."""

    key: str
    stored_holds: Optional[bool]
    recomputed_holds: Optional[bool]
    outcome: str
    message: str

    def __post_init__(self):
        # the message may quote the file (a key, a value): shown as text, never as terminal control
        object.__setattr__(self, "message", printable(self.message))

    @property
    def confirmed(self) -> bool:
        return self.outcome == "confirmed"

    def __repr__(self) -> str:
        return f"<ClaimCheck {self.key}: {self.outcome} — {self.message[:80]}>"

    def to_dict(self) -> dict:
        return {"key": self.key, "stored_holds": self.stored_holds, "recomputed_holds": self.recomputed_holds,
                "outcome": self.outcome, "message": self.message}


@dataclass(frozen=True, kw_only=True)
class VerificationReport:
    """All checks of one certificate; ``passed`` iff every check is confirmed."""

    checks: tuple

    @property
    def passed(self) -> bool:
        return all(c.confirmed for c in self.checks)

    @property
    def internal_errors(self) -> tuple:
        return tuple(c for c in self.checks if c.outcome == "internal_error")

    def __repr__(self) -> str:
        wrong = sum(c.outcome == "wrong" for c in self.checks)
        return (f"<VerificationReport: {'passed' if self.passed else 'FAILED'}, {len(self.checks)} checks, "
                f"{wrong} wrong, {len(self.internal_errors)} internal errors>")

    def to_dict(self) -> dict:
        """``{"passed", "checks": [ClaimCheck.to_dict() ...]}``."""
        return {"passed": self.passed, "checks": [c.to_dict() for c in self.checks]}

    def table(self) -> str:
        from ..core.format import table

        def word(h, integrity):
            return "-" if integrity else {True: "holds", False: "fails", None: "undecided"}[h]
        return table(("claim", "stored", "recomputed", "result", "message"),
                     [(c.key, word(c.stored_holds, c.key in INTEGRITY_CHECKS),
                       word(c.recomputed_holds, c.key in INTEGRITY_CHECKS),
                       {"confirmed": "confirmed", "wrong": "WRONG"}.get(c.outcome, "INTERNAL ERROR"), c.message)
                      for c in self.checks])


def _integrity(key: str, ok: bool, message: str) -> ClaimCheck:
    return ClaimCheck(key=key, stored_holds=None, recomputed_holds=None,
                      outcome="confirmed" if ok else "wrong", message=message)


def _decode_claim(definition, raw) -> Claim:
    """A stored claim as a :class:`Claim` (numbers decoded), checked against its definition: the
    fields and their types, title, kind, hypotheses, the schema of its numbers (lossless floats,
    finite unless the schema allows otherwise) and the names of its proofs.  A certificate stores no
    reason: the claim's reason is what :func:`_check_claim` finds."""
    if not isinstance(raw, dict):
        raise Mismatch(f"a claim must be an object, got {type(raw).__name__}")
    missing = [k for k in CLAIM_FIELDS if k not in raw]
    if missing:
        raise Mismatch(f"fields {missing} missing")
    if not (raw["holds"] is True or raw["holds"] is False or raw["holds"] is None) \
            or not isinstance(raw["hypotheses"], list) \
            or not all(isinstance(x, dict) for x in (raw["numbers"], raw["proofs"])):
        raise Mismatch("holds, hypotheses, numbers or proofs of the wrong type")
    schema = {n.name: n for n in definition.numbers}
    plain = [name for name, value in raw["numbers"].items()
             if name in schema and not schema[name].integer and not isinstance(value, dict)]
    if plain:
        raise Mismatch(f"numbers {plain} are not stored in the lossless form {{'value', 'hex'}}")
    try:
        numbers, witness = decode(raw["numbers"]), decode(raw["witness"])
    except (TamperedNumber, ValueError, TypeError, KeyError, OverflowError) as exc:
        raise Mismatch(f"malformed numbers: {exc}") from None
    try:
        claim = Claim(key=raw["key"], title=raw["title"], kind=raw["kind"], hypotheses=tuple(raw["hypotheses"]),
                      holds=raw["holds"], method=raw["method"], reason="not yet verified",
                      numbers=StoredNumbers(numbers), witness=witness, proofs=StoredProofs(raw["proofs"]))
    except (InputError, TypeError, ValueError) as exc:
        raise Mismatch(f"malformed claim: {exc}") from None
    for name, value in (("title", definition.title), ("kind", definition.kind),
                        ("hypotheses", definition.hypotheses)):
        if getattr(claim, name) != value:
            raise Mismatch(f"{name} {getattr(claim, name)!r} is not the registry's {value!r}")
    definition.check_schema(claim.numbers)
    if not definition.witness and claim.witness is not None and not (definition.failure_outcome and not claim.numbers):
        raise Mismatch(f"a witness is stored, but {definition.key} has none (only a design that could not be built "
                       "names its parameter)")
    unknown = sorted(set(claim.proofs) - set(definition.proofs))
    if unknown:
        raise Mismatch(f"proofs {unknown} are not in the schema of {definition.key}")
    return claim


def _top_level_problem(cert) -> Optional[str]:
    """Why ``cert`` is not even shaped like a certificate (None when it is)."""
    if not isinstance(cert, dict):
        return f"a certificate is a JSON object, got {type(cert).__name__}"
    missing = [k for k in REQUIRED_FIELDS if k not in cert]
    if missing:
        return f"fields {missing} missing"
    if not isinstance(cert["spec"], dict):
        return "'spec' must be the spec itself (an object), not a file name: a certificate is self-contained"
    if not isinstance(cert["claims"], list) or not all(isinstance(c, dict) and isinstance(c.get("key"), str)
                                                       for c in cert["claims"]):
        return "'claims' must be a list of objects, each with a string 'key'"
    if not isinstance(cert["plant_hash"], str):
        return "'plant_hash' must be a string"
    return None




def check_verification_size(spec, cert: dict, *, allow_large: bool = False):
    """Refuse, before any work, a certificate whose verification would exceed the limits: the closed loop it
    rebuilds and simulates (:func:`nmpnn_design.controller.limits.estimate` of its spec with the evidence runs, each
    integrated twice) and the proof leaves it replays (:data:`MAX_PROOF_NODES_TOTAL`).

    Returns
    -------
    SizeEstimate
        The estimate of the spec (also when ``allow_large`` lets it pass above the limits).

    Raises
    ------
    CertificateError
        Above a limit without ``allow_large``; the parameter is the spec entry (or ``proofs``) to blame and the
        message carries the estimate.
    """
    size = estimate(spec, simulations=closed_loop_runs(spec))
    if not size.holds and not allow_large:
        raise CertificateError(f"verifying it needs {size.reason}; pass {OVERRIDE_FLAG} (allow_large=True) to "
                               "verify it anyway", size.parameter)
    nodes = sum(proof["n_nodes"] for claim in cert["claims"] if isinstance(claim.get("proofs"), dict)
                for proof in claim["proofs"].values()
                if isinstance(proof, dict) and isinstance(proof.get("n_nodes"), int)
                and not isinstance(proof["n_nodes"], bool) and proof["n_nodes"] > 0)
    if nodes > MAX_PROOF_NODES_TOTAL and not allow_large:
        raise CertificateError(f"its stored proofs have {nodes} branch-and-bound nodes in all, more than the "
                               f"{MAX_PROOF_NODES_TOTAL} verify replays by default (about 20 µs a node); pass "
                               f"{OVERRIDE_FLAG} (allow_large=True) to replay them anyway", "proofs")
    return size


def verify_certificate(cert: dict, *, memo: Optional[Memo] = None, allow_large: bool = False) -> VerificationReport:
    """Recompute every claim of a loaded certificate (see
    :func:`~nmpnn_design.claims.certificate.load_certificate`).

    Every claim of the registry must be present exactly once; unknown keys are wrong.  Claims are
    re-decided in registry order; a claim whose hypotheses or the claims it reads
    (:attr:`ClaimDef.reads`) are wrong is not re-decided (it cannot be confirmed either).

    Parameters
    ----------
    cert : dict
    memo : Memo, optional
        Where the recomputations of this verification are kept (:class:`~nmpnn_design.core.memo.Memo`).
        Default: an empty one, so nothing computed elsewhere in the process is used.  A caller that
        verifies many certificates of one design may pass one memo to all of them: it holds
        recomputations from the spec and stored numbers only, never a number read from a certificate
        as such, so a forged certificate cannot profit from an earlier genuine one.
    allow_large : bool
        Verify also a certificate above the size limits (:func:`check_verification_size`).

    Raises
    ------
    CertificateError
        Before any work, when the verification would exceed the size limits and ``allow_large`` is False.
    """
    memo = Memo() if memo is None else memo
    if not isinstance(memo, Memo):
        raise InputError(f"must be a nmpnn_design.core.memo.Memo, got {type(memo).__name__}", "memo")
    problem = _top_level_problem(cert)
    if problem:
        return VerificationReport(checks=(_integrity("claims", False, problem),))
    # the closed schema: a field the toolbox does not write (a "hоlds" in Cyrillic beside "holds", a "signature")
    # is something a reader may be shown and nothing checks, so the certificate is wrong; the claims are still
    # re-decided, so that the report says what else is wrong
    violation = _schema.problem(certificate_schema(), cert)
    checks = [_integrity("schema", violation is None, violation or "every field is one of the schema's")]
    try:
        spec = load_spec(cert["spec"])
    except NmpnnError as exc:
        return VerificationReport(checks=(*checks, _integrity("spec", False, f"spec does not load: {exc}")))
    check_verification_size(spec, cert, allow_large=allow_large)
    recomputed_hash = plant_hash(spec.plant)
    checks.append(_integrity("plant_hash", recomputed_hash == cert["plant_hash"],
                             "matches the spec's plant" if recomputed_hash == cert["plant_hash"]
                             else f"stored {cert['plant_hash'][:12]}… ≠ recomputed {recomputed_hash[:12]}…"))
    checks.append(_integrity("graph", cert["graph"] == graph(),
                             "the dependency graph is the registry's" if cert["graph"] == graph()
                             else f"stored graph {cert['graph']} is not the registry's {graph()}"))
    keys = [raw["key"] for raw in cert["claims"]]
    known = {d.key for d in REGISTRY}
    problems = [f"unknown claim {k!r}" for k in keys if k not in known]
    problems += [f"claim {d.key!r} missing" for d in REGISTRY if d.key not in keys]
    problems += [f"claim {k!r} appears {keys.count(k)} times" for k in sorted(set(keys)) if keys.count(k) > 1]
    checks.append(_integrity("claims", not problems, "; ".join(problems) or "every claim of the registry, once"))
    stored_by_key = {raw["key"]: raw for raw in cert["claims"]}
    earlier, wrong = StoredClaims(), set()
    for definition in REGISTRY:
        raw = stored_by_key.get(definition.key)
        if raw is None:
            continue
        check, claim = _check_claim(spec, definition, raw, earlier, wrong, memo)
        checks.append(check)
        if claim is not None:      # its reason is the check's message (a certificate stores none): derived here
            earlier[definition.key] = dataclasses.replace(claim, reason=check.message)
        if not check.confirmed:
            wrong.add(definition.key)
    checks.append(_conclusion_check(cert, earlier))
    return VerificationReport(checks=tuple(checks))


def _conclusion_check(cert: dict, claims: dict) -> ClaimCheck:
    """The stored conclusion section equals the one derived from the stored claims (each of which was
    re-decided above)."""
    if set(claims) != {d.key for d in REGISTRY}:
        return _integrity("conclusion", False, "not derived: some claims could not be read")
    derived = conclusion(claims)
    if cert["conclusion"] != derived:
        differing = sorted(k for k in derived if not isinstance(cert["conclusion"], dict)
                           or cert["conclusion"].get(k) != derived[k])
        return _integrity("conclusion", False, f"stored conclusion differs from the claims' in {differing}")
    return _integrity("conclusion", True, "derived from the claims: " + derived["statement"])


def _check_claim(spec, definition, raw: dict, earlier: dict, wrong: set, memo: Memo) -> tuple:
    """Re-decide one stored claim; ``(ClaimCheck, decoded claim or None)``.

    A claim that is well formed (it decodes and fits its schema) is handed to the later claims
    even when it is wrong, so that the graph logic still sees its verdict; but a claim that reads
    a wrong claim is not re-decided.  The stored method must be the one the re-decision
    establishes (its own, weakened by its hypotheses').  The caller hands the claim on with the check's
    message as its reason (the certificate stores none), so that what a reader is shown of it, e.g. the
    closed-loop verdict's reason in the conclusion's statement, is derived by verify."""
    stored = raw.get("holds")
    claim = None

    def outcome(kind, message, recomputed=None):
        shown = stored if (stored is True or stored is False or stored is None) else None
        return ClaimCheck(key=definition.key, stored_holds=shown, recomputed_holds=recomputed, outcome=kind,
                          message=message)
    try:
        claim = _decode_claim(definition, raw)     # well formed: later claims may read it
        broken = [h for h in definition.hypotheses if earlier[h].holds is not True]
        if claim.holds is True and broken:
            raise Mismatch(f"holds while its hypothesis {', '.join(broken)} does not")
        unreliable = sorted(wrong & set(definition.hypotheses + definition.reads))
        if unreliable:
            raise Mismatch(f"not re-decided: it rests on {', '.join(unreliable)}, which is wrong")
        definition.check_shapes(claim.numbers, {"n_eta": spec.plant.n_eta, "r": spec.plant.r})
        try:
            own, method, message = definition.verify(spec, claim, earlier, memo)
        except NmpnnError as exc:            # the stored numbers are not valid input of a check
            raise Mismatch(f"the stored numbers are not valid: {exc}") from None
        unused = sorted(set(claim.proofs) - claim.proofs.read)
        if unused:
            raise Mismatch(f"stored proofs {unused} are not replayed: the verdict does not rest on them")
        holds, method, message = conclude(own, method, message, definition.hypotheses, earlier)
    except Mismatch as exc:
        return outcome("wrong", str(exc)), claim
    except Exception as exc:                      # a bug of the toolbox, not of the certificate
        where = traceback.extract_tb(exc.__traceback__)[-1]
        message = (f"internal error in the verifier ({type(exc).__name__}: {exc}, {where.filename}:{where.lineno}); "
                   "please report it")
        return outcome("internal_error", message), claim
    if holds is not stored:
        return outcome("wrong", f"verdict differs: {message}", holds), claim
    if method != claim.method:
        return outcome("wrong", f"method: stored {claim.method!r}, but the verdict rests on {method!r}", holds), claim
    return outcome("confirmed", message, holds), claim
