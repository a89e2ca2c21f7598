"""Certificates: the versioned JSON record of one design, claim by claim.

Schema ``nmpnn-design-certificate`` version 7 (documented in ``docs/certificate.md``; its JSON
Schema, generated from the claims registry by :func:`certificate_schema`, is
``docs/certificate.schema.json``)::

    {
      "schema": "nmpnn-design-certificate", "schema_version": 7,
      "created": ISO time, "toolbox_version": str, "versions": {package: version},
      "spec": {... the spec as a TOML-equivalent dict ...},
      "plant_hash": sha256 of the plant's symbolic expressions,
      "graph": {claim key: [hypothesis keys]},
      "claims": [ {"key", "title", "kind", "hypotheses", "holds" (true/false/null), "method",
                   "numbers": {name: lossless}, "witness": {name: lossless} | null,
                   "proofs": {name: stored branch-and-bound proof}} ],
      "conclusion": {(a) hypotheses, (b) the paper's conclusions, (c) the toolbox's own verdicts and
                     the simulation evidence, "paper_contradicted", "statement"}
    }

*Lossless* numbers are ``{"value": readable, "hex": float.hex}`` (arrays: nested lists of
both plus ``"shape"``; complex: ``{"re": lossless, "im": lossless}``).  The verifier reads the
hex form and rejects a file whose readable value disagrees with it (tampering with either is
detected).  A claim stores what ``verify`` checks and nothing else: no free text (a reason would be
read and trusted without being checked: ``verify`` states its own, derived from what it recomputed, and
the conclusion's statement is derived from the verified claims and compared verbatim), no diagnostics
(the design's own :class:`~nmpnn_design.design.DesignReport` has them and the design's reasons), and its proofs
in the compressed ``bisection-preorder-v2`` form (:meth:`~nmpnn_design.proofs.cover.CoverProof.to_dict`).  Older versions
are recognised and refused with a message naming the version (:data:`OLD_VERSIONS`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import stat
import unicodedata
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from ..core.errors import CertificateError
from ..core.files import write_text
from ..core.jsonable import to_jsonable
from ..core.validate import OVERRIDE_FLAG
from ..core.verdict import VERDICT_WORDS
from ..core.version import __version__

__all__ = ["SCHEMA", "SCHEMA_VERSION", "REQUIRED_FIELDS", "CLAIM_FIELDS", "OLD_VERSIONS", "DEPENDENCIES",
           "TamperedNumber", "encode", "decode", "plant_hash", "dependency_versions", "claim_entry", "build_certificate",
           "write_certificate", "MAX_FILE_BYTES", "MAX_PROOF_NODES_TOTAL", "MAX_DEPTH", "MAX_INT_DIGITS", "parse_strict", "load_certificate",
           "certificate_schema"]

SCHEMA = "nmpnn-design-certificate"
SCHEMA_VERSION = 7

#: Top-level fields every certificate has besides its identification and provenance.
REQUIRED_FIELDS = ("spec", "plant_hash", "graph", "claims", "conclusion")

#: The fields of a stored claim (:func:`claim_entry`), in the order they are written.
CLAIM_FIELDS = ("key", "title", "kind", "hypotheses", "holds", "method", "numbers", "witness", "proofs")

#: What each older schema version lacks (the refusal message).
OLD_VERSIONS = {1: "nmpnn-design 0.1: it has no dependency graph and no stored proofs",
                2: "nmpnn-design 0.2: it has no model-validity claim, no closed-loop verdicts of the toolbox "
                   "(local stability, simulation evidence) and no conclusion section",
                3: "nmpnn-design 0.3: its closed-loop verdicts carry no error estimates (they are not portable "
                   "between machines) and its proofs are in the uncompressed v1 form",
                4: "nmpnn-design 0.4: its claims store free-text reasons that nothing checks",
                5: "nmpnn-design 0.4: its local stability counts eigenvalues near 1 as the manifold of equilibria and "
                   "it has no long runs (rates, drift, where the runs settle)"}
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


def claim_entry(claim) -> dict:
    """The stored form of a :class:`~nmpnn_design.claims.Claim` (:data:`CLAIM_FIELDS`): numbers and witness
    lossless, proofs as stored; no reason and no diagnostics (free text nothing would check)."""
    entry = {"key": claim.key, "title": claim.title, "kind": claim.kind, "hypotheses": list(claim.hypotheses),
             "holds": claim.holds, "method": claim.method, "numbers": encode(claim.numbers),
             "witness": None if claim.witness is None else encode(claim.witness), "proofs": claim.proofs}
    assert tuple(entry) == CLAIM_FIELDS
    return entry


def build_certificate(design) -> dict:
    """The certificate of a :class:`~nmpnn_design.design.Design` (every claim of the registry)."""
    from .registry import conclusion, graph

    claims = [claim_entry(claim) for claim in design.claims]
    return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "toolbox_version": __version__, "versions": dependency_versions(),
            "spec": to_jsonable(design.spec.raw), "plant_hash": plant_hash(design.spec.plant),
            "graph": graph(), "claims": claims, "conclusion": conclusion(design.claims)}


def write_certificate(cert: dict, path: Union[str, Path]) -> Path:
    """Write a certificate dict to ``path`` as strict JSON, atomically (:mod:`nmpnn_design.core.files`: whole or not
    at all; parents created); returns the path.

    Parameters
    ----------
    cert : dict
        A certificate (:func:`build_certificate`, ``Design.certificate()``).
    path : str or Path
        The file.
    """
    return write_text(path, json.dumps(cert, indent=1, ensure_ascii=False, allow_nan=False) + "\n")


#: Largest certificate file read without ``allow_large`` (bytes; the committed ones are below 70 kB).
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Most branch-and-bound nodes of all the stored proofs of one certificate that verify replays without
#: ``allow_large`` (the committed certificates have at most 250 000; 2²¹ nodes replay in about 40 s).
MAX_PROOF_NODES_TOTAL = 1 << 21
#: Deepest nesting of arrays and objects read (a certificate of this version needs 7).
MAX_DEPTH = 32
#: Most digits of a JSON integer (every stored integer is below 2⁵³, 16 digits).
MAX_INT_DIGITS = 20


class _NotStrict(ValueError):
    """The text is not the strict JSON a certificate is written as."""


def _strict_object(pairs: list) -> dict:
    out = {}
    for key, value in pairs:
        if key in out:
            raise _NotStrict(f"duplicate key {key!r} (another JSON reader may read the other value)")
        if not unicodedata.is_normalized("NFC", key):
            raise _NotStrict(f"key {key!r} is not in Unicode normal form NFC")
        out[key] = value
    return out


def _no_constant(name: str):
    raise _NotStrict(f"the literal {name} is not JSON (a certificate writes 'inf', '-inf' and 'nan' as strings)")


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _NotStrict(f"an integer of {len(text.lstrip('-'))} digits (at most {MAX_INT_DIGITS})")
    return int(text)


def _depth_problem(text: str) -> Optional[str]:
    """Nesting deeper than :data:`MAX_DEPTH` (found before parsing, so that no parser recursion runs away)."""
    depth, in_string, escaped = 0, False, False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return f"nested deeper than {MAX_DEPTH} levels"
        elif ch in "]}":
            depth -= 1
    return None


def parse_strict(text: str) -> Any:
    """Parse certificate text as strict JSON: no duplicate keys, no NaN/Infinity literals, keys in NFC, integers of
    at most :data:`MAX_INT_DIGITS` digits, nesting of at most :data:`MAX_DEPTH` levels.

    Raises
    ------
    CertificateError
        Naming what is not strict (parameter ``certificate``).
    """
    problem = _depth_problem(text)
    if problem:
        raise CertificateError(f"not a certificate: {problem}", "certificate")
    try:
        value = json.loads(text, object_pairs_hook=_strict_object, parse_constant=_no_constant,
                           parse_int=_bounded_int)
        json.dumps(value, ensure_ascii=False).encode("utf-8")      # a lone surrogate (\\ud800) is no text
        return value
    except UnicodeEncodeError:
        raise CertificateError("not strict JSON: a string with a lone surrogate escape (not Unicode text)",
                               "certificate") from None
    except _NotStrict as exc:
        raise CertificateError(f"not strict JSON: {exc}", "certificate") from None
    except json.JSONDecodeError as exc:
        raise CertificateError(f"not valid JSON (truncated?): {exc}", "certificate") from None
    except (RecursionError, ValueError) as exc:
        raise CertificateError(f"not a certificate: {type(exc).__name__}: {exc}", "certificate") from None


def _read_bounded(path: Path, limit: Optional[int]) -> str:
    """The text of a regular file of at most ``limit`` bytes (None: any size).  The file is opened without
    blocking and checked on the open descriptor: a FIFO or device is refused without waiting for a writer, a
    larger file before it is read."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise CertificateError(f"cannot read {path}: not a regular file", "certificate")
            if limit is not None and st.st_size > limit:
                raise CertificateError(f"{path} has {st.st_size} bytes, more than the limit of {limit} (a "
                                       f"certificate of this toolbox has well under 1 MB); pass {OVERRIDE_FLAG} "
                                       "(allow_large=True) to read it anyway", "certificate")
            data = fh.read() if limit is None else fh.read(limit + 1)
        if limit is not None and len(data) > limit:
            raise CertificateError(f"{path} grew beyond the limit of {limit} bytes while it was read", "certificate")
        return data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CertificateError(f"cannot read {path}: {exc}", "certificate") from None


def load_certificate(path: Union[str, Path], *, allow_large: bool = False) -> dict:
    """Read and structurally validate a certificate.

    The file must be a regular file of at most :data:`MAX_FILE_BYTES` bytes (``allow_large``: no size limit) and
    strict JSON (:func:`parse_strict`); the schema and version are checked here, the closed schema of every field by
    :func:`~nmpnn_design.claims.verify.verify_certificate` (a field that breaks it makes the certificate wrong).

    Parameters
    ----------
    path : str or Path
        The certificate file.
    allow_large : bool
        Read a file above :data:`MAX_FILE_BYTES` too.

    Raises
    ------
    CertificateError
        Unreadable or oversized file, not strict JSON (e.g. truncated, a duplicate key, NaN), wrong schema name,
        unknown schema version, or missing top-level fields.
    """
    if not isinstance(allow_large, bool):
        raise CertificateError(f"must be True or False, got {allow_large!r}", "allow_large")
    text = _read_bounded(Path(path), None if allow_large else MAX_FILE_BYTES)
    cert = parse_strict(text)
    if not isinstance(cert, dict) or cert.get("schema") != SCHEMA:
        raise CertificateError(f"{path} is not an {SCHEMA} file", "schema")
    version = cert.get("schema_version")
    if version in OLD_VERSIONS:
        raise CertificateError(f"{path} is a schema version {version} certificate ({OLD_VERSIONS[version]}), and "
                               f"this toolbox verifies version {SCHEMA_VERSION} only; regenerate it with "
                               "'nmpnn-design design SPEC -o CERT'", "schema_version")
    if version != SCHEMA_VERSION:
        raise CertificateError(f"unknown schema version {version!r} "
                               f"(this toolbox reads version {SCHEMA_VERSION})", "schema_version")
    for key in REQUIRED_FIELDS:
        if key not in cert:
            raise CertificateError(f"missing field {key!r}", key)
    if not isinstance(cert["claims"], list) or not all(isinstance(c, dict) for c in cert["claims"]):
        raise CertificateError("'claims' must be a list of objects", "claims")
    return cert


# -- the JSON Schema, generated from the claims registry ----------------------------------------
_LOSSLESS_FLOAT = {"type": "object", "required": ["value", "hex"], "additionalProperties": False,
                   "properties": {"value": {"type": ["number", "string"]}, "hex": {"type": "string"}}}
_LOSSLESS_ARRAY = {"type": "object", "required": ["value", "hex", "shape"], "additionalProperties": False,
                   "properties": {"value": {"type": "array"}, "hex": {"type": "array"},
                                  "shape": {"type": "array", "items": {"type": "integer"}}}}


def _complex(base: dict) -> dict:
    return {"type": "object", "required": ["re", "im"], "additionalProperties": False,
            "properties": {"re": base, "im": base}}


#: A coordinate of a witness: a lossless number, array or complex, an integer, or a short name.
_WITNESS_VALUE = {"anyOf": [_LOSSLESS_FLOAT, _LOSSLESS_ARRAY, _complex(_LOSSLESS_FLOAT), _complex(_LOSSLESS_ARRAY),
                            {"type": "integer"}, {"type": "string", "maxLength": 200}]}
_KEY_LISTS = {"type": "object", "required": list(VERDICT_WORDS.values()), "additionalProperties": False,
              "properties": {w: {"type": "array", "items": {"type": "string"}} for w in VERDICT_WORDS.values()}}


def _number_schema(number) -> dict:
    if number.integer and number.shape == "scalar":
        return {"type": "integer", "description": number.description,
                **({"minimum": 0} if number.nonnegative else {})}
    base = _LOSSLESS_FLOAT if number.shape == "scalar" else _LOSSLESS_ARRAY
    if number.complex:
        base = _complex(base)
    sign = " (≥ 0)" if number.nonnegative else ""
    return dict(base, description=f"{number.shape}{sign}: {number.description}".rstrip(": "))


def certificate_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a certificate of this :data:`SCHEMA_VERSION`, derived from the registry.

    Closed at every level (``additionalProperties: false``): a field the toolbox does not write is not part of a
    certificate (:func:`nmpnn_design.claims.verify.verify_certificate` reports it wrong before anything else).  Only the
    spec is an open object here: its whitelist parser (:func:`nmpnn_design.model.spec.load_spec`) refuses unknown keys.
    """
    from .registry import CONCLUSION_PARTS, REGISTRY

    claim_schemas = []
    for d in REGISTRY:
        numbers = {"type": "object", "additionalProperties": False,
                   "required": [n.name for n in d.numbers if not n.optional],
                   "properties": {n.name: _number_schema(n) for n in d.numbers}}
        if d.failure_outcome:          # a design that could not be built: no numbers, the parameter as the witness
            numbers = {"anyOf": [numbers, {"const": {}}]}
        claim_schemas.append({
            "title": d.title, "type": "object", "additionalProperties": False,
            "required": list(CLAIM_FIELDS),
            "properties": {
                "key": {"const": d.key}, "title": {"const": d.title}, "kind": {"const": d.kind},
                "hypotheses": {"const": list(d.hypotheses)},
                "holds": {"type": ["boolean", "null"]},
                "method": {"enum": ["exact", "proved", "sampled", "numeric"]},
                "numbers": numbers,
                "witness": {"type": ["object", "null"], "additionalProperties": _WITNESS_VALUE,
                            "description": d.witness},
                "proofs": {"type": "object", "additionalProperties": False,
                           "properties": {name: {"type": "object"} for name in d.proofs}}}})
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"nmpnn-design-certificate-v{SCHEMA_VERSION}",
        "title": f"nmpnn-design certificate, schema version {SCHEMA_VERSION}",
        "type": "object", "additionalProperties": False,
        "required": ["schema", "schema_version", "created", "toolbox_version", "versions", *REQUIRED_FIELDS],
        "properties": {
            "schema": {"const": SCHEMA}, "schema_version": {"const": SCHEMA_VERSION},
            "created": {"type": "string", "maxLength": 64}, "toolbox_version": {"type": "string", "maxLength": 64},
            "versions": {"type": "object", "additionalProperties": False, "required": list(DEPENDENCIES),
                         "properties": {name: {"type": ["string", "null"], "maxLength": 64} for name in DEPENDENCIES}},
            "spec": {"type": "object"},
            "plant_hash": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
            "graph": {"const": {d.key: list(d.hypotheses) for d in REGISTRY}},
            "claims": {"type": "array", "items": {"oneOf": claim_schemas},
                       "minItems": len(REGISTRY), "maxItems": len(REGISTRY)},
            "conclusion": {"type": "object", "description": "derived from the claims (claims.conclusion); verify "
                                                            "recomputes it",
                           "additionalProperties": False,
                           "required": [*CONCLUSION_PARTS.values(), "paper_contradicted", "statement"],
                           "properties": {**{part: _KEY_LISTS for part in CONCLUSION_PARTS.values()},
                                          "paper_contradicted": {"type": "boolean"},
                                          "statement": {"type": "string"}}}}}
