"""The one protocol every result with a verdict speaks (docs/architecture.md).

A result with a verdict is a frozen, keyword-only dataclass with

``holds``
    ``True`` (holds), ``False`` (fails) or ``None`` (undecided);
``method``
    how it was decided, one of :data:`METHODS`:

    * ``"exact"``   -- exact rational arithmetic or certified root isolation;
    * ``"proved"``  -- a rigorous proof (interval branch and bound, ball arithmetic);
    * ``"sampled"`` -- evidence from sample points, not a proof;
    * ``"numeric"`` -- floating point (solver output, eigenvalues, SVD, integration);
``reason``
    why, in one sentence a user can quote;
``witness``
    the point / frequency / root that decided it (a dict), or None;

as fields or properties, and it mixes in :class:`Verdict`, which adds
:attr:`~Verdict.verdict_word`, a one-line ``repr``, ``_repr_html_`` for notebooks,
``str`` = the class's ``summary()`` when it has one, and a default ``to_dict()``
that carries the four protocol keys.  Results without a verdict mix in
:class:`Brief` for the one-line repr only.

A class names its key numbers for the repr in ``_key_numbers`` (attribute or
property names; None values are skipped) and may override ``_headline()`` (default:
the reason).

>>> from nmpnn_design.error_dynamics.spr.decision import spr_test
>>> r = spr_test([1, 1], [1, 3, 2])
>>> r.holds, r.method, r.verdict_word
(True, 'exact', 'holds')
"""

from __future__ import annotations

import dataclasses
import html
from typing import Any, Optional

from . import format as _format
from .errors import InputError
from .jsonable import dataclass_to_dict, to_jsonable

__all__ = ["METHODS", "VERDICT_WORDS", "REPR_LIMIT", "all_of", "check_method", "exceeds", "verdict_of", "Brief",
           "Verdict"]

#: The closed set of ways a verdict is decided.
METHODS = ("exact", "proved", "sampled", "numeric")
#: holds -> word.
VERDICT_WORDS = {True: "holds", False: "fails", None: "undecided"}
#: Longest one-line repr (characters).
REPR_LIMIT = 160
_COLOURS = {"holds": "#1a7f37", "fails": "#cf222e", "undecided": "#9a6700"}


def check_method(method: Any, parameter: str = "method") -> str:
    """``method`` if it is one of :data:`METHODS`, else :class:`InputError`."""
    if method not in METHODS:
        raise InputError(f"must be one of {METHODS}, got {method!r}", parameter)
    return method


def verdict_of(holds: Optional[bool]) -> str:
    """``"holds"``, ``"fails"`` or ``"undecided"``."""
    return VERDICT_WORDS[None if holds is None else bool(holds)]


def exceeds(value: float, threshold: float, band: float) -> Optional[bool]:
    """The one decision of a number against a threshold in floating point, with an undecided band.

    True when ``value > threshold + band``, False when ``value < threshold − band``, None in between
    (and for NaN): a number on the threshold is undecided, never a coin toss between machines.  The
    band is the caller's documented error estimate of ``value`` (e.g. an eigenvalue's condition number
    times the uncertainty of its matrix); ``band = 0`` decides every number off the threshold.

    >>> exceeds(1.0, 0.5, 0.1), exceeds(0.55, 0.5, 0.1), exceeds(0.3, 0.5, 0.1)
    (True, None, False)
    """
    if not band >= 0:
        raise InputError(f"must be a non-negative number, got {band!r}", "band")
    if value > threshold + band:
        return True
    if value < threshold - band:
        return False
    return None


def all_of(*verdicts: Optional[bool]) -> Optional[bool]:
    """The conjunction of verdicts: False when one fails, else None when one is undecided, else True.

    >>> all_of(True, None), all_of(None, False), all_of(True, True)
    (None, False, True)
    """
    if any(v is False for v in verdicts):
        return False
    return None if any(v is None for v in verdicts) else True


class Brief:
    """One-line ``repr`` (and a minimal ``_repr_html_``) for result dataclasses.

    Use with ``@dataclass(frozen=True, kw_only=True, repr=False)`` so that the
    dataclass does not replace the repr.
    """

    #: Attribute names shown as ``name = value`` in the repr.
    _key_numbers: tuple = ()

    def key_numbers(self) -> dict:
        """The numbers a user quotes, by name (None values left out)."""
        out = {}
        for name in self._key_numbers:
            value = getattr(self, name, None)
            if value is not None:
                out[name] = value
        return out

    def _headline(self) -> str:
        """What this is, in a few words (before the key numbers)."""
        return ""

    def _numbers_text(self) -> str:
        return ", ".join(f"{k} = {_format.value(v)}" for k, v in self.key_numbers().items())

    def __repr__(self) -> str:
        prefix = f"<{type(self).__name__}"
        numbers = self._numbers_text()
        room = REPR_LIMIT - len(prefix) - len(numbers) - 6
        head = _format.shorten(self._headline(), max(room, 20))
        body = "; ".join(part for part in (head, numbers) if part)
        return _format.shorten(f"{prefix}: {body}" if body else prefix, REPR_LIMIT - 1) + ">"

    def __str__(self) -> str:
        summary = getattr(self, "summary", None)
        return summary() if callable(summary) else repr(self)

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(_format.value(v))}</td></tr>"
                       for k, v in self.key_numbers().items())
        head = html.escape(self._headline())
        return (f"<table><tr><th colspan='2'>{html.escape(type(self).__name__)}</th></tr>"
                + (f"<tr><td colspan='2'>{head}</td></tr>" if head else "") + rows + "</table>")


class Verdict(Brief):
    """Mixin of the verdict protocol (module docstring).

    The class provides ``holds``, ``method``, ``reason`` and ``witness`` (fields or
    properties):

    Attributes
    ----------
    holds : bool or None
        The verdict; None: undecided.
    method : {"exact", "proved", "numeric", "sampled"}
        How it was decided (:data:`METHODS`).
    reason : str
        One line for humans, with the numbers it rests on.
    witness : dict or None
        The counterexample, or the point that decided it.

    ``__post_init__`` here checks that ``method`` is one of
    :data:`METHODS` and ``holds`` is True, False or None (numpy bools are
    normalised when ``holds`` is a field).
    """

    def __post_init__(self):
        names = {f.name for f in dataclasses.fields(self)} if dataclasses.is_dataclass(self) else set()
        holds = self.holds
        if holds is not None and not isinstance(holds, bool):
            if "holds" not in names or type(holds).__name__ != "bool_":
                raise InputError(f"must be True, False or None, got {holds!r}", "holds")
            object.__setattr__(self, "holds", bool(holds))
        check_method(self.method)

    @property
    def verdict_word(self) -> str:
        """``"holds"``, ``"fails"`` or ``"undecided"``."""
        return verdict_of(self.holds)

    def _headline(self) -> str:
        return str(self.reason)

    def __repr__(self) -> str:
        prefix = f"<{type(self).__name__}: {self.verdict_word} ({self.method})"
        numbers = self._numbers_text()
        room = REPR_LIMIT - len(prefix) - len(numbers) - 6
        head = _format.shorten(self._headline(), max(room, 24))
        text = prefix + (f" — {head}" if head else "") + (f"; {numbers}" if numbers else "")
        return _format.shorten(text, REPR_LIMIT - 1) + ">"

    def _repr_html_(self) -> str:
        word = self.verdict_word
        witness = self.witness
        cells = [("verdict", f"<b style='color:{_COLOURS[word]}'>{word}</b>"),
                 ("method", html.escape(str(self.method))),
                 ("reason", html.escape(str(self.reason))),
                 ("witness", html.escape(_format.value(witness) if witness is not None else "—"))]
        cells += [(html.escape(k), html.escape(_format.value(v))) for k, v in self.key_numbers().items()]
        rows = "".join(f"<tr><td style='text-align:left'>{k}</td><td style='text-align:left'>{v}</td></tr>"
                       for k, v in cells)
        return f"<table><tr><th colspan='2'>{html.escape(type(self).__name__)}</th></tr>{rows}</table>"

    def protocol_dict(self) -> dict:
        """``{"holds", "method", "reason", "witness"}`` (JSON types)."""
        return {"holds": self.holds, "method": self.method, "reason": self.reason,
                "witness": to_jsonable(self.witness)}

    def to_dict(self) -> dict:
        """Every field (JSON types) plus the four protocol keys."""
        return dataclass_to_dict(self) | self.protocol_dict()
