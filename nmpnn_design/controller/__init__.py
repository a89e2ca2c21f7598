"""The controller of Fig. 1: the MLP with its tapped delay line (:mod:`.nn`), the linear compensator,
adaptive laws and robustifying term assembled into one CasADi Function (:mod:`.build`), its export for other
tools (:mod:`.export`), and the size estimate every build is priced with first (:mod:`.limits`).

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["build", "export", "limits", "nn"]
