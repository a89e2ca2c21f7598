"""Number, array and point formatting for reasons, summaries and reprs (one home).

Every reason string and every one-line repr of a result formats its numbers here,
so that "0.30899", "-0.1+2j" and "(z1 = 0, u = 1)" look the same everywhere.
"""

from __future__ import annotations

import html
import math
import unicodedata
from fractions import Fraction
from typing import Any, Iterable, Mapping, Optional

import numpy as np

__all__ = ["number", "complex_number", "root", "eigenvalues", "point", "interval", "intervals",
           "value", "shorten", "table", "html_table", "printable"]


def number(x, digits: int = 6) -> str:
    """A real number with ``digits`` significant digits (``:.6g`` by default)."""
    return f"{float(x):.{digits}g}"


def complex_number(z, digits: int = 6, zero: float = 1e-12) -> str:
    """``-1.5`` for a (numerically) real z, else ``-1.5+2j`` (|Im z| ≤ ``zero`` counts as real)."""
    z = complex(z)
    if abs(z.imag) < zero:
        return f"{z.real:.{digits}g}"
    return f"{z.real:.{digits}g}{z.imag:+.{digits}g}j"


def root(z, digits: int = 6, zero: float = 1e-300) -> str:
    """A root of a polynomial in s: ``s = -1`` or ``s = -1 + 2j``."""
    z = complex(z)
    if abs(z.imag) < zero:
        return f"s = {z.real:.{digits}g}"
    return f"s = {z.real:.{digits}g} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.{digits}g}j"


def eigenvalues(values: Iterable, digits: int = 6, zero: float = 1e-12) -> str:
    """``[-1, -2+1j, -2-1j]``."""
    return "[" + ", ".join(complex_number(z, digits, zero) for z in values) + "]"


def point(p: Optional[Mapping], digits: int = 6, empty: str = "none") -> str:
    """``(z1 = 0, u = 1.5)`` for a named point, ``empty`` for None / {}."""
    if not p:
        return empty
    return "(" + ", ".join(f"{k} = {float(v):.{digits}g}" for k, v in p.items()) + ")"


def kc(spec_kc, value: Optional[float] = None, digits: int = 4, source: Optional[str] = None) -> str:
    """``k_c = 0.2249 (auto)`` for the spec's ``"auto"`` with the value chosen, ``k_c = 468.4 (auto FALLBACK:
    no admissible k_c)`` when ``"auto"`` fell back (``source="fallback"``, :class:`~nmpnn_design.section3.reference.KcChoice`),
    ``k_c = -4`` for a given one, ``k_c = auto`` when the chosen value is not known (plot titles, summaries)."""
    if spec_kc != "auto":
        return f"k_c = {float(spec_kc):.{digits}g}"
    if value is None:
        return "k_c = auto"
    return f"k_c = {float(value):.{digits}g} " + ("(auto FALLBACK: no admissible k_c)" if source == "fallback"
                                                   else "(auto)")


def interval(lo, hi, digits: int = 6) -> str:
    """``(lo, hi)`` (open interval)."""
    return f"({float(lo):.{digits}g}, {float(hi):.{digits}g})"


def intervals(pieces: Iterable, digits: int = 6) -> str:
    """``(a, b) ∪ (c, d)``; the empty string for no pieces."""
    return " ∪ ".join(interval(lo, hi, digits) for lo, hi in pieces)


def _float_text(x: float, digits: int) -> str:
    """``x`` with ``digits`` significant digits, and more while the rounded text is a round number that ``x`` is
    not (0.99999996 is never shown as ``1``: a spectral radius must show which side of 1 it lies on)."""
    if not math.isfinite(x):
        return str(x)
    text = f"{x:.{digits}g}"
    while float(text) != x and digits < 17 and len(text.split("e")[0].replace("-", "").replace(".", "").strip("0")) <= 1:
        digits += 1
        text = f"{x:.{digits}g}"
    return text


def value(v: Any, digits: int = 5, max_items: int = 4) -> str:
    """Compact rendering of any key number for a one-line repr.

    Floats with ``digits`` significant digits, complex as ``a+bj``, short arrays and
    tuples in brackets, long ones by shape, dicts as named points, strings as they are.
    """
    if v is None:
        return "None"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, Fraction):
        return f"{float(v):.{digits}g}"
    if isinstance(v, (float, np.floating)):
        return _float_text(float(v), digits)
    if isinstance(v, (complex, np.complexfloating)):
        return complex_number(v, digits)
    if isinstance(v, str):
        return v
    if isinstance(v, Mapping):
        items = list(v.items())
        text = ", ".join(f"{k} = {value(x, digits, max_items)}" for k, x in items[:max_items])
        return "(" + text + (", …" if len(items) > max_items else "") + ")"
    if isinstance(v, np.ndarray) or isinstance(v, (list, tuple)):
        arr = np.asarray(v, dtype=object)
        if arr.ndim > 1 or arr.size > max_items:
            return f"array{tuple(arr.shape)}" if isinstance(v, np.ndarray) else f"[{arr.size} items]"
        return "[" + ", ".join(value(x, digits, max_items) for x in arr.tolist()) + "]"
    return str(v)


def shorten(text: str, limit: int) -> str:
    """``text`` cut to at most ``limit`` characters (with an ellipsis), on one line."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    return text[:max(limit - 1, 0)].rstrip() + "…"


def table(header, rows) -> str:
    """A fixed-width text table; the last column is not padded."""
    rows = [tuple(map(str, header))] + [tuple(map(str, r)) for r in rows]
    widths = [max(len(r[i]) for r in rows) for i in range(len(header) - 1)]
    lines = []
    for i, r in enumerate(rows):
        lines.append("  ".join(r[j].ljust(widths[j]) for j in range(len(widths))) + "  " + r[-1])
        if i == 0:
            lines.append("-" * (sum(widths) + 2 * len(widths) + len(r[-1])))
    return "\n".join(lines)


def html_table(header, rows) -> str:
    """An HTML table for notebooks (cells escaped)."""
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def printable(text: str) -> str:
    """``text`` with every control or format character but newline and tab written as its escape (``\\x1b``,
    ``\\u202e``): a message that quotes a file's content cannot move the cursor, clear the screen or reorder what a
    terminal shows (a forged certificate once printed "all claims confirmed" over its own verdict)."""
    return "".join(ch if ch in "\n\t" or unicodedata.category(ch) not in ("Cc", "Cf", "Cs") else
                   ascii(ch)[1:-1] for ch in text)
