"""Section 4.2 of the paper: the error dynamics (24)-(32) and the polynomials they are built from
(:mod:`.linear`), the exact SPR test with its KYP certificate (33)-(34) or counterexample, and SPR synthesis
(:mod:`.spr`), and passivity indices (:mod:`.passivity`).

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["linear", "passivity", "spr"]
