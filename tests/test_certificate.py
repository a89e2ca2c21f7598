"""Certificates (schema v6): round trip design -> verify, seeded mutations of numbers, verdicts, the
dependency graph and the stored proofs, unreadable and version-1 files, internal errors."""

import base64
import copy
import json
import random
import zlib

import numpy as np
import pytest
from helpers import agreement, design, verify
from helpers import certificate as built

import nmpnn_design as nd
from nmpnn_design import cli
from nmpnn_design.claims.certificate import (
    SCHEMA_VERSION,
    TamperedNumber,
    decode,
    encode,
    load_certificate,
    write_certificate,
)
from nmpnn_design.claims.registry import by_key
from nmpnn_design.core.errors import CertificateError
from nmpnn_design.proofs.cover import CoverProof


@pytest.fixture
def certificate(example_name):
    return built(example_name)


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
    report = verify(load_certificate(path))
    assert report.passed, report.table()
    # (the CLI's fresh verification of a written certificate: test_cli.py, paper and paper_repaired)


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
    arr = np.array(value, dtype=complex if np.iscomplexobj(value) else float, copy=True)
    flat = arr.reshape(-1)
    if flat.size == 0:
        return None
    i = rng.randrange(flat.size)
    flat[i] = flat[i] * (1 + rng.choice([-1, 1]) * 10 ** rng.uniform(-6, -1)) + rng.choice([-1, 1]) * 1e-3
    return encode(arr.item() if arr.ndim == 0 else arr)


def _cover(tree, axes) -> str:
    """The ``cover`` entry of a proof with these preorder bits and axis indices (bisection-preorder-v2)."""
    raw = np.packbits(np.asarray(tree, dtype=np.uint8)).tobytes() + np.asarray(axes, dtype=np.uint8).tobytes()
    return base64.b64encode(zlib.compress(raw)).decode()


def mutate_proof(stored, rng):
    """A stored proof changed so that it no longer proves the statement or no longer parses, re-encoded
    consistently where it can be, so that only the replay (or the strict reader) can catch it: the tree
    collapsed to its root (a proof of more than one leaf), another statement (bound or box), a truncated or
    padded cover, a wrong node count, an axis index outside the box.  (A proof's leaf bounds are not stored
    since schema 4, and a tree changed into another valid cover is still a proof: soundness rests on the
    replay alone.)"""
    proof = CoverProof.from_dict(stored)
    d = copy.deepcopy(stored)
    kinds = ["statement_bound", "statement_box", "truncated", "node_count"]
    if proof.n_leaves > 1:
        kinds += ["collapsed", "axis_out_of_range"]
    kind = rng.choice(kinds)
    if kind == "collapsed":
        d["cover"], d["n_nodes"] = _cover([0], []), 1
    elif kind == "statement_bound":
        d["bound"] = (float.fromhex(d["bound"]) + 1e-3).hex()
    elif kind == "statement_box":
        d["lower"][0] = (float.fromhex(d["lower"][0]) * 0.999 - 1e-6).hex()
    elif kind == "truncated":
        d["cover"] = d["cover"][: max(4, len(d["cover"]) // 2 // 4 * 4)]
    elif kind == "node_count":
        d["n_nodes"] += 2
    else:
        axes = proof.axes.copy()
        axes[rng.randrange(len(axes))] = len(proof.names)
        d["cover"] = _cover(proof.tree, axes)
    return kind, d


def mutations(cert, n, seed):
    rng = random.Random(seed)
    targets = [("graph", None, None)]
    for ci, claim in enumerate(cert["claims"]):
        targets.append(("holds", ci, None))
        targets.append(("hypotheses", ci, None))
        for field in ("numbers", "witness"):
            for path in numeric_leaves(claim.get(field) or {}):
                targets.append((field, ci, path))
        for name in claim["proofs"]:
            targets += [("proofs", ci, name)] * 4
    for _ in range(n):
        kind, ci, path = rng.choice(targets)
        bad = copy.deepcopy(cert)
        if kind == "graph":
            key = rng.choice(list(bad["graph"]))
            bad["graph"][key] = bad["graph"][key][1:] if bad["graph"][key] else ["assumption1.stabilizability"]
            yield "graph", f"graph.{key}", bad
            continue
        claim = bad["claims"][ci]
        if kind == "holds":
            claim["holds"] = rng.choice([h for h in (True, False, None) if h != claim["holds"]])
        elif kind == "hypotheses":
            claim["hypotheses"] = claim["hypotheses"][1:] if claim["hypotheses"] else ["assumption1.sector"]
        elif kind == "proofs":
            what, claim["proofs"][path] = mutate_proof(claim["proofs"][path], rng)
            path = (path, what)
        else:
            new = mutate_number(get(claim[kind], path), rng)
            if new is None:
                continue
            set_(claim[kind], path, new)
        yield kind, f"{claim['key']}.{kind}{'' if path is None else '.' + '.'.join(map(str, path))}", bad


def db_du_by_differences(spec, point, h=1e-6):
    """∂b/∂u at a witness point by central differences of the plant's b (independent of the
    toolbox's symbolic derivative)."""
    z = [point[n] for n in spec.plant.symbols.z_names]
    eta = [point[n] for n in spec.plant.symbols.eta_names]
    b = spec.plant.b_function
    return (float(b(z, eta, point["u"] + h)) - float(b(z, eta, point["u"] - h))) / (2 * h)


def still_a_counterexample(bad, key) -> bool:
    """Is the (mutated) witness of ``key`` still a genuine counterexample?  Then accepting it is
    right: a witness is any point where the claim fails, not a particular one."""
    spec = nd.load_spec(bad["spec"])
    witness = decode(claim(bad, key)["witness"])
    box = spec.sets.full
    if not all(box.range_of(n)[0] <= v <= box.range_of(n)[1] for n, v in witness.items()):
        return False
    b_u = db_du_by_differences(spec, witness)
    if key == "assumption2.input_sign":
        return abs(b_u) < 1e-6 or np.sign(b_u) != claim(bad, key)["numbers"]["sign"]
    return key == "assumption3.contraction" and min(b_u * 1.0, 2 * 1.0 - abs(b_u)) <= 0   # b-hat = u


@pytest.mark.slow
def test_every_seeded_mutation_is_detected(certificate):
    tried, kinds, moved = 0, set(), 0
    for kind, label, bad in mutations(certificate, 60, seed=12345):
        report = verify(bad)
        assert not report.internal_errors, report.table()
        tried += 1
        kinds.add(kind)
        if report.passed and kind == "witness":
            assert still_a_counterexample(bad, label.split(".witness.")[0]), label
            moved += 1
            continue
        if report.passed and kind == "numbers":
            key, name = label.split(".numbers.")[0], label.split(".numbers.")[1].split(".")[0]
            before = np.ravel(decode(claim(certificate, key)["numbers"][name]))
            moved_by = np.nan_to_num(np.abs(np.ravel(decode(claim(bad, key)["numbers"][name])) - before))   # NaN: unchanged
            i = int(np.argmax(moved_by))
            change = moved_by[i]
            assert change <= agreement(key, name, before[i]), label          # moved within what verify tolerates
            moved += 1
            continue
        assert not report.passed, f"mutation {label} was not detected"
    assert tried >= 50 and tried - moved >= 40
    assert {"holds", "numbers"} <= kinds


@pytest.mark.parametrize("key, proof", [("assumption1.sector", "sector"), ("theorem1.isps", "isps"),
                                        ("assumption3.contraction", "sign"),
                                        ("assumption2.input_sign", "signed_db_du")])
@pytest.mark.parametrize("seed", range(6))
def test_every_proof_mutation_of_the_repaired_certificate_is_detected(key, proof, seed):
    bad = built("paper_repaired")
    target = claim(bad, key)
    what, target["proofs"][proof] = mutate_proof(target["proofs"][proof], random.Random(seed))
    report = verify(bad)
    check = next(c for c in report.checks if c.key == key)
    assert check.outcome == "wrong" and "proof" in check.message, (what, check.message)


def test_a_removed_proof_is_detected():
    bad = built("paper_repaired")
    del claim(bad, "theorem1.isps")["proofs"]["isps"]
    check = next(c for c in verify(bad).checks if c.key == "theorem1.isps")
    assert check.outcome == "wrong" and "no" in check.message and "proof" in check.message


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
    ("assumption3.contraction", "numbers", "contraction_bound", None),
    ("assumption2.input_sign", "numbers", "proved_lower_bound", None),
])
def test_named_numbers_of_the_repaired_certificate_are_pinned(key, field, name, index):
    bad = built("paper_repaired")
    target = claim(bad, key)[field]
    target[name] = bump(target[name], index)
    assert not verify(bad).passed


@pytest.mark.parametrize("key, name", [
    ("assumption3.contraction", "z1"), ("assumption3.contraction", "u"),
    ("section42.spr", "omega"), ("section42.spr", "re_G"), ("section42.kyp", "omega"),
])
def test_every_witness_coordinate_of_the_paper_certificate_is_pinned(key, name):
    bad = built("paper")
    witness = claim(bad, key)["witness"]
    witness[name] = encode(decode(witness[name]) + 0.01)
    assert not verify(bad).passed


def test_a_witness_moved_along_an_axis_the_condition_ignores_is_still_a_witness():
    """(23) for the paper does not depend on z2: the moved point is another genuine
    counterexample (checked independently by differences), and verify accepts it; moved outside
    the box it is rejected."""
    good = built("paper")
    witness = claim(good, "assumption3.contraction")["witness"]
    witness["z2"] = encode(decode(witness["z2"]) + 0.01)
    assert still_a_counterexample(good, "assumption3.contraction")
    assert verify(good).passed
    witness["z2"] = encode(-2.5)
    assert not verify(good).passed


@pytest.mark.slow
def test_every_verdict_flip_is_detected(certificate):
    for i, c in enumerate(certificate["claims"]):
        for flipped in (True, False, None):
            if flipped == c["holds"]:
                continue
            bad = copy.deepcopy(certificate)
            bad["claims"][i]["holds"] = flipped
            assert not verify(bad).passed, f"{c['key']}: {c['holds']} -> {flipped}"


def test_a_conclusion_that_holds_while_a_hypothesis_fails_is_rejected():
    """Flip Assumption 2 of the certified design to 'fails': Theorem 2, which still says 'holds',
    is rejected by the graph logic, not only by its own recomputation."""
    bad = built("paper_repaired")
    claim(bad, "assumption2.input_sign")["holds"] = False
    checks = {c.key: c for c in verify(bad).checks}
    assert checks["theorem2.tracking"].outcome == "wrong"
    assert "holds while its hypothesis assumption2.input_sign does not" in checks["theorem2.tracking"].message


def test_the_dependency_graph_is_checked():
    bad = built("paper_repaired")
    bad["graph"]["theorem3.small_gain"] = ["theorem1.isps"]
    checks = {c.key: c for c in verify(bad).checks}
    assert checks["graph"].outcome == "wrong"
    bad = built("paper_repaired")
    claim(bad, "theorem3.small_gain")["hypotheses"] = ["theorem1.isps"]
    checks = {c.key: c for c in verify(bad).checks}
    assert checks["theorem3.small_gain"].outcome == "wrong" and "hypotheses" in checks["theorem3.small_gain"].message


def test_a_changed_plant_is_detected_also_with_its_hash_recomputed():
    """A forger who changes the plant can recompute the plant hash too: the claims must then be wrong on their own
    (they are re-decided from the changed spec), besides the plant hash when it is left alone."""
    from nmpnn_design.claims.certificate import plant_hash

    bad = built("paper_repaired")
    bad["spec"]["plant"]["b"] = bad["spec"]["plant"]["b"] + " + 0.001*u"
    checks = {c.key: c for c in verify(bad).checks}
    assert checks["plant_hash"].outcome == "wrong"
    bad["plant_hash"] = plant_hash(nd.load_spec(bad["spec"]).plant)
    checks = {c.key: c for c in verify(bad).checks}
    assert checks["plant_hash"].confirmed
    assert [k for k, c in checks.items() if not c.confirmed], "a changed plant passed with its hash recomputed"


def test_missing_or_extra_claims_are_detected(certificate):
    bad = copy.deepcopy(certificate)
    bad["claims"] = bad["claims"][1:]
    assert not verify(bad).passed
    bad = copy.deepcopy(certificate)
    bad["claims"].append(dict(bad["claims"][0], key="assumption9.made_up"))
    assert not verify(bad).passed


def test_malformed_numbers_are_wrong_not_internal_errors():
    for mutate in (lambda c: c["numbers"].pop("b"),
                   lambda c: c["numbers"].__setitem__("a", "zero"),
                   lambda c: c["numbers"].__setitem__("a", [1, 2, 3]),
                   lambda c: c.__setitem__("proofs", {"isps": {"format": "nonsense"}}),
                   lambda c: c.__setitem__("method", "guessed")):
        bad = built("paper_repaired")
        mutate(claim(bad, "theorem1.isps"))
        report = verify(bad)
        assert not report.passed and not report.internal_errors, report.table()


def test_an_exception_inside_a_verifier_is_an_internal_error(monkeypatch, tmp_path, capsys):
    path = write_certificate(built("paper_repaired"), tmp_path / "c.json")

    def broken(self, spec, claim, earlier, memo):
        raise ZeroDivisionError("a bug")
    monkeypatch.setattr(type(by_key()["section42.spr"]), "verify", broken)
    report = verify(load_certificate(path))
    assert [c.key for c in report.internal_errors] == ["section42.spr"]
    assert cli.main(["verify", str(path)]) == cli.EXIT_INTERNAL
    out = capsys.readouterr().out
    assert "INTERNAL ERROR" in out and "ZeroDivisionError" in out


def test_unreadable_and_version_1_files_exit_2(certificate, tmp_path, capsys):
    path = write_certificate(certificate, tmp_path / "c.json")
    text = path.read_text()
    (tmp_path / "trunc.json").write_text(text[: len(text) // 2])
    assert cli.main(["verify", str(tmp_path / "trunc.json")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    future = dict(certificate, schema_version=SCHEMA_VERSION + 1)
    write_certificate(future, tmp_path / "future.json")
    assert cli.main(["verify", str(tmp_path / "future.json")]) == 2
    assert "unknown schema version" in capsys.readouterr().err
    old = dict(certificate, schema_version=1)
    write_certificate(old, tmp_path / "old.json")
    assert cli.main(["verify", str(tmp_path / "old.json")]) == 2
    assert "schema version 1" in capsys.readouterr().err
    assert cli.main(["verify", str(tmp_path / "absent.json")]) == 2
    with pytest.raises(CertificateError):
        load_certificate(tmp_path / "absent.json")


def test_verify_replays_and_does_not_search(monkeypatch):
    """verify never calls the branch-and-bound search: it replays the stored proofs."""
    import nmpnn_design.proofs.prover as prover

    cert = built("paper_repaired")
    design("paper_repaired")                         # (designed before the search is forbidden)

    def forbidden(*args, **kwargs):
        raise AssertionError("verify searched")
    monkeypatch.setattr(prover, "prove", forbidden)
    assert nd.verify_certificate(cert).passed
