"""The claims registry: one definition per claim, from which everything else is derived.

:data:`REGISTRY` lists every claim in dependency order (a claim's hypotheses come before it).
:func:`compute_claims` runs their ``compute`` for a :class:`~nmpnn_design.design.Design`,
:func:`nmpnn_design.claims.verify.verify_certificate` their ``verify``; the claim table of
``docs/certificate.md`` (:func:`claims_table`) and the JSON Schema of the certificate
(:func:`nmpnn_design.claims.certificate.certificate_schema`) are generated from it.

Groups: :mod:`.assumptions` (Assumptions 1–3), :mod:`.theorem1` (Section 3, Theorem 1),
:mod:`.theorem2` (Section 4.2, Theorem 2), :mod:`.theorem3` (Theorem 3, and the toolbox's own verdicts on the closed
loop).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.verdict import VERDICT_WORDS
from .assumptions import Contraction, InputSign, ModelFinite, Stabilizability
from .base import KINDS, Claim, ClaimDef, Mismatch, Number, conclude
from .theorem1 import ISPS, KcAdmissible, Lyapunov, Sector
from .theorem2 import KYP, SPR, AdaptiveLaw, ErrorDynamicsStructure, Theorem2
from .theorem3 import ClosedLoopVerdict, LocalStabilityClaim, LongRuns, SmallGain

__all__ = ["CERTIFYING_KINDS", "CONCLUSION_PARTS", "KINDS", "REGISTRY", "Certification", "Claim", "ClaimDef",
           "Mismatch", "Number", "by_key", "certification", "claims_table", "compute_claims", "conclude", "conclusion",
           "graph"]

#: Every claim, in dependency order.
REGISTRY: tuple = (ModelFinite(), Stabilizability(), InputSign(), Contraction(), Sector(), Lyapunov(), KcAdmissible(),
                   ISPS(), ErrorDynamicsStructure(), SPR(), KYP(), AdaptiveLaw(), Theorem2(), SmallGain(),
                   LocalStabilityClaim(), LongRuns(), ClosedLoopVerdict())


def by_key() -> dict:
    """``{key: ClaimDef}`` of :data:`REGISTRY`."""
    return {d.key: d for d in REGISTRY}


def graph() -> dict:
    """The dependency graph ``{key: [hypothesis keys]}`` (stored in every certificate)."""
    return {d.key: list(d.hypotheses) for d in REGISTRY}


def compute_claims(design) -> tuple:
    """Every claim of :data:`REGISTRY` for ``design``, with the hypothesis logic applied (the long stages report
    through the design's own ``progress``)."""
    earlier = {}
    for definition in REGISTRY:
        earlier[definition.key] = definition.evaluate(design, earlier)
    return tuple(earlier.values())


#: The kinds of claim that must all hold for a design to be *certified*: the hypotheses of the paper's theorems and
#: their conclusions (one definition for tune's feasibility, the refusal of an export and the main job's summary).
CERTIFYING_KINDS = ("hypothesis", "conclusion")


@dataclass(frozen=True)
class Certification:
    """Whether a design is certified (every claim of :data:`CERTIFYING_KINDS` holds) and, when not, which claims
    do not hold: ``failing`` is a tuple of ``(key, "fails" | "undecided", reason)`` in registry order (the reason is
    empty for the claims of a certificate as stored: a certificate stores no reason)."""

    certified: bool
    failing: tuple

    def summary(self) -> str:
        """One line: ``CERTIFIED: ...`` or ``NOT CERTIFIED: key fails (reason); ...``."""
        if self.certified:
            return "CERTIFIED: every hypothesis and conclusion of the paper's theorems holds"
        return "NOT CERTIFIED: " + "; ".join(f"{key} {word}" + (f" ({reason})" if reason else "")
                                             for key, word, reason in self.failing)

    def to_dict(self) -> dict:
        return {"certified": self.certified, "summary": self.summary(),
                "failing": [{"key": key, "verdict": word, "reason": reason} for key, word, reason in self.failing]}


def certification(claims) -> Certification:
    """The :class:`Certification` of a design's claims (:class:`Claim` objects, or the claims of a certificate as
    stored)."""
    kinds = {d.key: d.kind for d in REGISTRY}
    failing = []
    for claim in claims:
        key, holds, reason = ((claim["key"], claim["holds"], "") if isinstance(claim, dict)
                              else (claim.key, claim.holds, claim.reason))
        if kinds.get(key) in CERTIFYING_KINDS and holds is not True:
            failing.append((key, "fails" if holds is False else "undecided", reason))
    return Certification(certified=not failing, failing=tuple(failing))


#: The parts of a certificate's conclusion, by claim kind (docs/architecture.md: three kinds of statement kept apart).
CONCLUSION_PARTS = {"hypothesis": "hypotheses", "conclusion": "paper_conclusions", "established": "established",
                    "evidence": "evidence"}


def conclusion(claims) -> dict:
    """The conclusion section of a certificate, derived from its claims (one definition for ``design`` and
    ``verify``): per kind, the keys that hold, fail and are undecided; whether the paper's theorem is
    contradicted on this plant (:class:`~nmpnn_design.claims.theorem3.ClosedLoopVerdict`); a statement."""
    claims = list(claims.values()) if isinstance(claims, dict) else list(claims)
    out = {}
    for kind, part in CONCLUSION_PARTS.items():
        members = [c for c in claims if c.kind == kind]
        out[part] = {word: [c.key for c in members if c.verdict_word == word]
                     for word in VERDICT_WORDS.values()}
    verdict = next(c for c in claims if c.key == ClosedLoopVerdict.key)
    out["paper_contradicted"] = bool(verdict.numbers.get("paper_contradicted", 0))

    def tally(part):
        words = out[part]
        return ", ".join(f"{len(keys)} {word}" + (f" ({', '.join(keys)})" if keys and word != "holds" else "")
                         for word, keys in words.items() if keys) or "none"
    out["statement"] = (f"(a) hypotheses of the paper's theorems: {tally('hypotheses')}. "
                        f"(b) the paper's conclusions: {tally('paper_conclusions')}. "
                        f"(c) established by the toolbox: {tally('established')}; evidence: {tally('evidence')}. "
                        + f"Closed loop: {verdict.reason}")
    return out


def claims_table() -> str:
    """The Markdown table of the claims (generated into ``docs/certificate.md``)."""
    rows = ["| key | kind | hypotheses | numbers | witness | stored proofs | method |",
            "|---|---|---|---|---|---|---|"]
    for d in REGISTRY:
        numbers = ", ".join(f"`{n.name}`" + ("?" if n.optional else "") for n in d.numbers) or "—"
        rows.append(f"| `{d.key}` | {d.kind} | {', '.join(f'`{h}`' for h in d.hypotheses) or '—'} | "
                    f"{numbers} | {d.witness or '—'} | {', '.join(d.proofs) or '—'} | {d.method} |")
    return "\n".join(rows) + "\n\n`?`: present only in some outcomes (e.g. only when the claim holds).\n"


def _check_registry():
    seen = set()
    for d in REGISTRY:
        if d.kind not in KINDS:
            raise AssertionError(f"{d.key}: unknown kind {d.kind!r}")
        missing = [h for h in d.hypotheses if h not in seen]
        if missing:
            raise AssertionError(f"{d.key}: hypotheses {missing} are not earlier claims")
        seen.add(d.key)


_check_registry()
