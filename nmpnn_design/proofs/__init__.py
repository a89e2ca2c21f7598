"""Rigorous arithmetic: interval branch and bound with stored, replayable covers (:mod:`.interval`)
and exact rational / ball arithmetic (:mod:`.exact`).  Every "proved" of the toolbox rests on these.

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["exact", "interval"]
