"""The part of JSON Schema (draft 2020-12) that the certificate schema uses, checked without a dependency.

:func:`problem` returns the first place where a parsed JSON value breaks a schema, or None.  The keywords are
exactly those :func:`nmpnn_design.claims.certificate.certificate_schema` writes: ``type``, ``const``, ``enum``,
``required``, ``properties``, ``additionalProperties`` (``False`` or a schema), ``items``, ``minItems``,
``maxItems``, ``maxLength``, ``minimum``, ``pattern``, ``oneOf``, ``anyOf`` (``title``, ``description`` and ``$``-keywords
are annotations).  Another keyword is a bug of the schema and raises.  JSON semantics, not Python's: ``true``
is not the integer 1, ``1.0`` is not an integer, and ``const``/``enum`` compare types as well as values.
The test suite checks every verdict against the ``jsonschema`` package on mutated certificates.
"""

from __future__ import annotations

import re
from typing import Any, Optional

__all__ = ["problem"]

_ANNOTATIONS = {"title", "description", "$schema", "$id"}
_KEYWORDS = {"type", "const", "enum", "required", "properties", "additionalProperties", "items", "minItems",
             "maxItems", "maxLength", "minimum", "pattern", "oneOf", "anyOf"} | _ANNOTATIONS
_TYPES = {"object": lambda v: isinstance(v, dict), "array": lambda v: isinstance(v, list),
          "string": lambda v: isinstance(v, str), "boolean": lambda v: isinstance(v, bool),
          "null": lambda v: v is None,
          "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
          "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)}


def _same(a: Any, b: Any) -> bool:
    """JSON equality: the same type (booleans are not numbers) and value, recursively."""
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        return type(a) is type(b) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def _where(path: str) -> str:
    return path or "the certificate"


def problem(schema: dict, value: Any, path: str = "") -> Optional[str]:
    """The first violation of ``schema`` by ``value`` (``"claims[3].holds: ..."``), or None."""
    unknown = set(schema) - _KEYWORDS
    if unknown:
        raise ValueError(f"schema keywords {sorted(unknown)} are not supported")
    if "type" in schema:
        types = [schema["type"]] if isinstance(schema["type"], str) else schema["type"]
        if not any(_TYPES[t](value) for t in types):
            return f"{_where(path)}: must be of type {' or '.join(types)}, got {type(value).__name__}"
    if "const" in schema and not _same(value, schema["const"]):
        return f"{_where(path)}: must be {schema['const']!r:.120}"
    if "enum" in schema and not any(_same(value, e) for e in schema["enum"]):
        return f"{_where(path)}: must be one of {schema['enum']}, got {value!r:.60}"
    if "minimum" in schema and _TYPES["number"](value) and value < schema["minimum"]:
        return f"{_where(path)}: must be at least {schema['minimum']}, got {value!r}"
    if isinstance(value, str):
        if "maxLength" in schema and len(value) > schema["maxLength"]:
            return f"{_where(path)}: a string of {len(value)} characters (at most {schema['maxLength']})"
        if "pattern" in schema and not re.search(schema["pattern"], value):
            return f"{_where(path)}: must match {schema['pattern']!r}"
    if isinstance(value, dict):
        found = _object_problem(schema, value, path)
        if found:
            return found
    if isinstance(value, list):
        if "minItems" in schema and len(value) < schema["minItems"]:
            return f"{_where(path)}: {len(value)} items (at least {schema['minItems']})"
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            return f"{_where(path)}: {len(value)} items (at most {schema['maxItems']})"
        if "items" in schema:
            for i, item in enumerate(value):
                found = problem(schema["items"], item, f"{path}[{i}]")
                if found:
                    return found
    if "anyOf" in schema:
        found = [problem(s, value, path) for s in schema["anyOf"]]
        if all(found):
            return f"{_where(path)}: matches none of its {len(found)} forms (e.g. {found[0]})"
    if "oneOf" in schema:
        return _one_of_problem(schema["oneOf"], value, path)
    return None


def _object_problem(schema: dict, value: dict, path: str) -> Optional[str]:
    for key in schema.get("required", ()):
        if key not in value:
            return f"{_where(path)}: field {key!r} missing"
    properties = schema.get("properties", {})
    extra = schema.get("additionalProperties", True)
    for key, item in value.items():
        inner = f"{path}.{key}" if path else key
        if key in properties:
            found = problem(properties[key], item, inner)
        elif extra is False:
            found = f"{_where(path)}: unknown field {key!r}"
        elif isinstance(extra, dict):
            found = problem(extra, item, inner)
        else:
            found = None
        if found:
            return found
    return None


def _one_of_problem(alternatives: list, value: Any, path: str) -> Optional[str]:
    """Exactly one alternative must match; when none does, the violation of the alternative whose ``key``
    constant is the value's own (a claim's schema), else a summary."""
    found = [problem(s, value, path) for s in alternatives]
    matches = sum(f is None for f in found)
    if matches == 1:
        return None
    if matches > 1:
        return f"{_where(path)}: matches {matches} of its forms (exactly one is allowed)"
    if isinstance(value, dict):
        for alternative, reason in zip(alternatives, found):
            key = alternative.get("properties", {}).get("key", {})
            if "const" in key and _same(value.get("key"), key["const"]):
                return reason
        if "key" in value:
            return f"{_where(path)}: unknown claim key {value['key']!r:.80}"
    return f"{_where(path)}: matches none of its {len(found)} forms"
