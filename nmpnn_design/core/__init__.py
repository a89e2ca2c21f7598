"""The toolbox's own vocabulary, used by every part and depending on none: the errors
(:mod:`.errors`), verdicts with their method and witness (:mod:`.verdict`), compact boxes (:mod:`.sets`),
lossless JSON (:mod:`.jsonable`), input checks (:mod:`.validate`), number formatting (:mod:`.format`),
atomic files (:mod:`.files`), the memo of a session (:mod:`.memo`), figures (:mod:`.figure`), the
dependency-free JSON Schema check (:mod:`.schema`) and the version (:mod:`.version`).

The public names are those of :mod:`nmpnn_design` (``import nmpnn_design as nd``); this package
imports nothing itself, so that importing one of its modules loads only what that module needs.
"""

__all__ = ["errors", "figure", "files", "format", "jsonable", "memo", "schema", "sets", "validate", "verdict", "version"]
