"""The closed loop, plant with controller: the sampled-data simulator (:mod:`.simulate`), its compiled
stepper and the private cache of compiled libraries (:mod:`.stepper`, :mod:`.libcache`), basins of attraction
(:mod:`.basins`), local stability of the sampled-data loop (:mod:`.local_stability`), Theorem 3's small-gain
condition (56) (:mod:`.smallgain`), python-control interoperability (:mod:`.interop`) and the figures
(:mod:`.plots`).

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["basins", "interop", "libcache", "local_stability", "plots", "simulate", "smallgain", "stepper"]
