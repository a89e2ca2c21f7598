"""Certificates: the versioned JSON record of one design, claim by claim.

Schema ``nmpnn-design-certificate`` version 1 (documented in ``docs/certificate.md``)::

    {
      "schema": "nmpnn-design-certificate", "schema_version": 1,
      "created": ISO time, "toolbox_version": str, "versions": {package: version},
      "spec": {... the spec as a TOML-equivalent dict ...},
      "plant_hash": sha256 of the plant's symbolic expressions,
      "claims": [ {"key", "title", "holds" (true/false/null), "method", "summary",
                   "numbers": {name: lossless}, "witness": {name: lossless} | null,
                   "details": {...}} ]
    }

*Lossless* numbers are ``{"value": readable, "hex": float.hex}`` (arrays: nested lists of
both plus ``"shape"``; complex: ``{"re": lossless, "im": lossless}``).  The verifier reads the
hex form and rejects a file whose readable value disagrees with it (tampering with either is
detected).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from importlib.metadata import PackageNotFoundError, version as _version
from pathlib import Path
from typing import Any, Union

import numpy as np

from . import __version__
from .errors import CertificateError
from .results import to_jsonable

SCHEMA = "nmpnn-design-certificate"
SCHEMA_VERSION = 1
DEPENDENCIES = ("casadi", "numpy", "scipy", "control", "cvxpy", "clarabel", "matplotlib",
                "python-flint")


class TamperedNumber(ValueError):
    """A lossless number whose readable value disagrees with its hex form."""


# -- lossless numbers ---------------------------------------------------------------------------
def encode(x: Any) -> Any:
    """Lossless JSON form of a number, array, complex, or a dict/list of them."""
    if isinstance(x, dict):
        return {str(k): encode(v) for k, v in x.items()}
    if isinstance(x, (bool, np.bool_)) or x is None or isinstance(x, str):
        return to_jsonable(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (complex, np.complexfloating)):
        return {"re": encode(float(x.real)), "im": encode(float(x.imag))}
    if isinstance(x, (float, np.floating)):
        return {"value": to_jsonable(float(x)), "hex": float(x).hex()}
    arr = np.asarray(x)
    if arr.dtype == object or arr.ndim == 0 and not np.issubdtype(arr.dtype, np.number):
        return [encode(v) for v in x]
    if np.iscomplexobj(arr):
        return {"re": encode(arr.real.astype(float)), "im": encode(arr.imag.astype(float))}
    arr = arr.astype(float)
    hexes = np.vectorize(float.hex, otypes=[object])(arr) if arr.size else np.empty(arr.shape, object)
    return {"value": to_jsonable(arr), "hex": hexes.tolist(), "shape": list(arr.shape)}


def decode(x: Any) -> Any:
    """Inverse of :func:`encode`; raises :class:`TamperedNumber` on value/hex mismatch."""
    if isinstance(x, dict):
        if set(x) >= {"value", "hex"}:
            return _decode_lossless(x)
        if set(x) == {"re", "im"}:
            return decode(x["re"]) + 1j * decode(x["im"])
        return {k: decode(v) for k, v in x.items()}
    if isinstance(x, list):
        return [decode(v) for v in x]
    return x


def _decode_lossless(entry: dict):
    hexes, value = entry["hex"], entry["value"]
    if isinstance(hexes, str):
        exact = float.fromhex(hexes)
        _check_same(exact, value)
        return exact
    shape = tuple(entry.get("shape", ()))
    exact = np.array([float.fromhex(h) for h in np.ravel(np.array(hexes, dtype=object))],
                     dtype=float).reshape(shape)
    readable = np.array(_readable(value), dtype=float).reshape(shape)
    for a, b in zip(exact.ravel(), readable.ravel()):
        _check_same(a, b)
    return exact


def _readable(v):
    if isinstance(v, list):
        return [_readable(e) for e in v]
    return {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}.get(v, v) if isinstance(v, str) else v


def _check_same(exact: float, value):
    value = _readable(value)
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise TamperedNumber(f"readable value {value!r} is not a number")
    if math.isnan(exact) and math.isnan(value):
        return
    if float(value) != exact:
        raise TamperedNumber(f"readable value {value!r} differs from its hex form {exact!r}")


# -- building, writing, reading -----------------------------------------------------------------------
def plant_hash(plant) -> str:
    """sha256 of the plant's symbolic expressions (CasADi's printed forms, F, g, r, dim η)."""
    text = json.dumps(to_jsonable(plant.expression_strings()), sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def dependency_versions() -> dict:
    out = {}
    for name in DEPENDENCIES:
        try:
            out[name] = _version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def build_certificate(spec, report) -> dict:
    """The certificate of ``report`` (a :class:`~nmpnn_design.design.DesignReport`) for ``spec``."""
    claims = []
    for claim in report.claims:
        claims.append({"key": claim.key, "title": claim.title, "holds": claim.holds,
                       "method": claim.method, "summary": claim.summary,
                       "numbers": encode(claim.numbers),
                       "witness": None if claim.witness is None else encode(claim.witness),
                       "details": to_jsonable(claim.details)})
    return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "toolbox_version": __version__, "versions": dependency_versions(),
            "spec": to_jsonable(spec.raw), "plant_hash": plant_hash(spec.plant), "claims": claims}


def write_certificate(cert: dict, path: Union[str, Path]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cert, indent=1, ensure_ascii=False, allow_nan=False) + "\n",
                    encoding="utf-8")
    return path


def load_certificate(path: Union[str, Path]) -> dict:
    """Read and structurally validate a certificate.

    Raises
    ------
    CertificateError
        Unreadable file, invalid JSON (e.g. truncated), wrong schema name, unknown schema
        version, or missing top-level fields.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CertificateError(f"cannot read {path}: {exc}", "certificate") from None
    try:
        cert = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CertificateError(f"{path} is not valid JSON (truncated?): {exc}", "certificate") from None
    if not isinstance(cert, dict) or cert.get("schema") != SCHEMA:
        raise CertificateError(f"{path} is not an {SCHEMA} file", "schema")
    if cert.get("schema_version") != SCHEMA_VERSION:
        raise CertificateError(f"unknown schema version {cert.get('schema_version')!r} "
                               f"(this toolbox reads version {SCHEMA_VERSION})", "schema_version")
    for key in ("spec", "plant_hash", "claims"):
        if key not in cert:
            raise CertificateError(f"missing field {key!r}", key)
    if not isinstance(cert["claims"], list) or not all(isinstance(c, dict) for c in cert["claims"]):
        raise CertificateError("'claims' must be a list of objects", "claims")
    return cert
