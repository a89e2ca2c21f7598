"""Section 3 of the paper: the reference y_d(η) = kη + v(η) that makes the internal dynamics ISPS —
the gain k, the sector bound (2), P1 and Q1 of (7), k_c against (13) (:mod:`.reference`) — and Theorem 1's
certificate (10)-(14), proved with the true Δη (:mod:`.isps`).

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["isps", "reference"]
