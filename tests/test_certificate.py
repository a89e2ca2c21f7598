"""Certificates: round trip design -> verify, seeded mutations, unreadable files."""

import copy
import functools
import json
import random

import numpy as np
import pytest

from nmpnn_design import cli
from nmpnn_design.certificate import (SCHEMA_VERSION, TamperedNumber, build_certificate, decode,
                                      encode, load_certificate, write_certificate)
from nmpnn_design.design import run_design
from nmpnn_design.errors import CertificateError
from nmpnn_design.examples import load_example
from nmpnn_design.verify import verify_certificate


@functools.lru_cache(maxsize=None)
def built(name):
    spec = load_example(name)
    return build_certificate(spec, run_design(spec))


@pytest.fixture(scope="module", params=["paper", "paper_affine", "paper_repaired"])
def certificate(request):
    return copy.deepcopy(built(request.param))


def test_lossless_round_trip():
    values = {"x": 0.1, "tiny": 5e-324, "big": -1.7976931348623157e308, "inf": float("inf"),
              "arr": np.array([[1 / 3, -2.0], [np.pi, 1e-300]]), "c": 1 / 3 - 2j, "n": 7,
              "empty": np.zeros((0, 2))}
    enc = json.loads(json.dumps(encode(values)))
    dec = decode(enc)
    assert dec["x"] == 0.1 and dec["tiny"] == 5e-324 and dec["inf"] == float("inf")
    np.testing.assert_array_equal(dec["arr"], values["arr"])
    assert dec["c"] == values["c"] and dec["n"] == 7 and dec["empty"].shape == (0, 2)
    enc["arr"]["value"][1][0] = 3.14159
    with pytest.raises(TamperedNumber):
        decode(enc)


def test_round_trip_verifies(certificate, tmp_path):
    path = write_certificate(certificate, tmp_path / "cert.json")
    report = verify_certificate(load_certificate(path))
    assert report.passed, report.table()
    assert cli.main(["verify", str(path)]) == 0


def numeric_leaves(node, path=()):
    """Paths of every lossless number (or int) inside a claim's numbers/witness."""
    if isinstance(node, dict):
        if "hex" in node:
            yield path
            return
        for k, v in node.items():
            yield from numeric_leaves(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from numeric_leaves(v, path + (i,))
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path


def get(node, path):
    for p in path:
        node = node[p]
    return node


def set_(node, path, value):
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def mutate_number(entry, rng):
    """Change a lossless number consistently (value and hex), so only the maths can catch it."""
    if isinstance(entry, (int, float)):
        return entry + rng.choice([-1, 1]) * max(1, abs(entry))
    value = decode(entry)
    arr = np.array(value, dtype=float, copy=True)
    flat = arr.reshape(-1)
    if flat.size == 0:
        return None
    i = rng.randrange(flat.size)
    flat[i] = flat[i] * (1 + rng.choice([-1, 1]) * 10 ** rng.uniform(-6, -1)) + rng.choice([-1, 1]) * 1e-3
    return encode(float(arr) if arr.ndim == 0 else arr)


def mutations(cert, n, seed):
    rng = random.Random(seed)
    targets = []
    for ci, claim in enumerate(cert["claims"]):
        targets.append(("holds", ci, None))
        for field in ("numbers", "witness"):
            for path in numeric_leaves(claim.get(field) or {}):
                targets.append((field, ci, path))
    for _ in range(n):
        kind, ci, path = rng.choice(targets)
        bad = copy.deepcopy(cert)
        claim = bad["claims"][ci]
        if kind == "holds":
            claim["holds"] = rng.choice([h for h in (True, False, None) if h != claim["holds"]])
        else:
            new = mutate_number(get(claim[kind], path), rng)
            if new is None:
                continue
            set_(claim[kind], path, new)
        yield f"{claim['key']}.{kind}{'' if path is None else '.' + '.'.join(map(str, path))}", bad


def test_every_seeded_mutation_is_detected(certificate):
    tried = 0
    for label, bad in mutations(certificate, 60, seed=12345):
        report = verify_certificate(bad)
        assert not report.passed, f"mutation {label} was not detected"
        tried += 1
    assert tried >= 50


def claim(cert, key):
    return next(c for c in cert["claims"] if c["key"] == key)


def bump(entry, index=None):
    """Consistently re-encode a lossless number with one entry changed by 0.1 %."""
    value = np.array(decode(entry), dtype=float, copy=True)
    flat = value.reshape(-1)
    flat[0 if index is None else index] *= 1.001
    return encode(float(value) if value.ndim == 0 else value)


@pytest.mark.parametrize("key, field, name, index", [
    ("theorem1.lyapunov", "numbers", "P1", None),
    ("theorem1.lyapunov", "numbers", "Q1", None),
    ("theorem1.kc", "numbers", "k_c", None),
    ("theorem1.kc", "numbers", "kc_lower_bound", None),
    ("section42.kyp", "numbers", "P", 0),
    ("section42.kyp", "numbers", "P", 7),
    ("section42.kyp", "numbers", "Q", 0),
    ("section42.kyp", "numbers", "Q", 14),
    ("theorem1.isps", "numbers", "a", None),
    ("theorem1.isps", "numbers", "d", None),
    ("assumption1.sector", "numbers", "c0", None),
])
def test_named_numbers_of_the_repaired_certificate_are_pinned(key, field, name, index):
    bad = copy.deepcopy(built("paper_repaired"))
    target = claim(bad, key)[field]
    target[name] = bump(target[name], index)
    assert not verify_certificate(bad).passed


@pytest.mark.parametrize("key, name", [
    ("assumption3.contraction", "z1"), ("assumption3.contraction", "u"), ("assumption3.contraction", "z2"),
    ("section42.spr", "omega"), ("section42.spr", "re_G"), ("section42.kyp", "omega"),
])
def test_every_witness_coordinate_of_the_paper_certificate_is_pinned(key, name):
    bad = copy.deepcopy(built("paper"))
    witness = claim(bad, key)["witness"]
    witness[name] = encode(decode(witness[name]) + 0.01)
    assert not verify_certificate(bad).passed


def test_every_verdict_flip_is_detected(certificate):
    for i, c in enumerate(certificate["claims"]):
        for flipped in (True, False, None):
            if flipped == c["holds"]:
                continue
            bad = copy.deepcopy(certificate)
            bad["claims"][i]["holds"] = flipped
            assert not verify_certificate(bad).passed, f"{c['key']}: {c['holds']} -> {flipped}"


def test_tampered_spec_is_detected(certificate):
    bad = copy.deepcopy(certificate)
    bad["spec"]["plant"]["b"] = bad["spec"]["plant"]["b"] + " + 0.001*u"
    assert not verify_certificate(bad).passed
    bad = copy.deepcopy(certificate)
    bad["claims"] = bad["claims"][1:]
    assert not verify_certificate(bad).passed


def test_unreadable_files_exit_2(certificate, tmp_path, capsys):
    path = write_certificate(certificate, tmp_path / "c.json")
    text = path.read_text()
    (tmp_path / "trunc.json").write_text(text[: len(text) // 2])
    assert cli.main(["verify", str(tmp_path / "trunc.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    future = dict(certificate, schema_version=SCHEMA_VERSION + 1)
    write_certificate(future, tmp_path / "future.json")
    assert cli.main(["verify", str(tmp_path / "future.json")]) == 2
    assert "unknown schema version" in capsys.readouterr().err
    assert cli.main(["verify", str(tmp_path / "absent.json")]) == 2
    with pytest.raises(CertificateError):
        load_certificate(tmp_path / "absent.json")
