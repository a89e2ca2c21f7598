"""The plant in normal form (eq. 1) and what is assumed of it: expressions as data (:mod:`.expressions`),
the plant and Assumptions 1-2 (:mod:`.plant`), the spec and its whitelist parser (:mod:`.spec`), the model's
finiteness on the operating set (:mod:`.validity`), Assumption 3, the contraction condition (23)
(:mod:`.contraction`), and the built-in plants (:mod:`.examples`).

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["contraction", "examples", "expressions", "plant", "spec", "validity"]
