"""Rigorous arithmetic: interval rules (:mod:`.interval`), branch and bound over a box (:mod:`.prover`), stored,
replayable covers (:mod:`.cover`), and exact rational / ball arithmetic (:mod:`.exact`).  Every "proved" of the
toolbox rests on these.

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["cover", "exact", "interval", "prover"]
