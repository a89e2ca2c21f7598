"""Claims, certificates and their verification: the shape of a claim and the hypothesis logic (:mod:`.base`),
the claims of the paper's parts — Assumptions 1-3 and the model's finiteness (:mod:`.assumptions`), Section 3 and
Theorem 1 (:mod:`.theorem1`), Section 4.2 and Theorem 2 (:mod:`.theorem2`), Theorem 3 and the toolbox's own
verdicts on the closed loop (:mod:`.theorem3`) — the registry everything derives from (:mod:`.registry`), the
certificate format (:mod:`.certificate`) and its independent re-verification (:mod:`.verify`).

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["assumptions", "base", "certificate", "registry", "theorem1", "theorem2", "theorem3", "verify"]
