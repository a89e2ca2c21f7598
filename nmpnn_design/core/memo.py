"""Values computed once for one owner: a :class:`~nmpnn_design.design.Design`, one tune search, one
verification.

There is no process-wide memo: a value is shared only between the computations that hold the same
:class:`Memo`.  A :class:`~nmpnn_design.design.Design` owns one (its Section 3 sector fit, which a
tune search shares across its candidates by handing every candidate's Design the search's memo), and
:func:`~nmpnn_design.claims.verify.verify_certificate` starts from an empty one for every certificate unless
the caller passes its own (a caller verifying many certificates of one design, e.g. the tamper tests).
A verification never sees what a design computed: the two never hold the same memo, because
:class:`~nmpnn_design.design.Design` does not accept the memo of a verification and the memo of a
verification holds recomputations only (never a number read from a certificate).
"""

from __future__ import annotations

from typing import Callable, Hashable, TypeVar

__all__ = ["Memo"]

T = TypeVar("T")


class Memo:
    """A bounded map from keys to values computed once (cleared when ``limit`` entries are reached).

    Parameters
    ----------
    limit : int
        Entries kept before the memo is cleared (a long tune search of many boxes keeps at most this
        many sector proofs alive).

    Examples
    --------
    >>> memo = Memo()
    >>> memo(("square", 3), lambda: 3 * 3)
    9
    >>> memo(("square", 3), lambda: 0)       # computed once: the stored value
    9
    >>> len(memo)
    1
    """

    def __init__(self, limit: int = 256):
        self.limit = int(limit)
        self._values: dict = {}

    def __call__(self, key: Hashable, compute: Callable[[], T]) -> T:
        """``compute()`` the first time ``key`` is asked for, the stored value afterwards."""
        if key not in self._values:
            if len(self._values) >= self.limit:
                self._values.clear()
            self._values[key] = compute()
        return self._values[key]

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"<Memo: {len(self._values)} of at most {self.limit} values>"
