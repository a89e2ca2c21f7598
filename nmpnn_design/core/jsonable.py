"""Shared plumbing for result objects: JSON conversion.

Result objects are small frozen dataclasses (docs/architecture.md, Conventions).  Their
``to_dict()`` goes through :func:`to_jsonable`, which turns numpy arrays into
nested lists, fractions into exact ``"p/q"`` strings, complex numbers into
``{"re", "im"}`` and nested dataclasses into dicts.  (Certificates store floats
losslessly themselves: :mod:`nmpnn_design.claims.certificate`.)
"""

from __future__ import annotations

import dataclasses
import enum
import math
from fractions import Fraction
from typing import Any

import numpy as np

__all__ = ["to_jsonable", "dataclass_to_dict"]


def to_jsonable(obj: Any) -> Any:
    """Convert ``obj`` into plain JSON types (dict, list, str, float, int, bool, None).

    Non-finite floats become the strings ``"inf"``, ``"-inf"`` and ``"nan"`` so
    the output is strict JSON.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, bool):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        if math.isfinite(value):
            return value
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": to_jsonable(obj.real), "im": to_jsonable(obj.imag)}
    if isinstance(obj, Fraction):
        return f"{obj.numerator}/{obj.denominator}"
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        if hasattr(obj, "to_dict"):
            return obj.to_dict()
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    raise TypeError(f"cannot convert {type(obj).__name__} to JSON")


def dataclass_to_dict(obj: Any, exclude: tuple = ()) -> dict:
    """``to_dict`` body shared by result dataclasses: every field but ``exclude``."""
    return {f.name: to_jsonable(getattr(obj, f.name))
            for f in dataclasses.fields(obj) if f.name not in exclude}
