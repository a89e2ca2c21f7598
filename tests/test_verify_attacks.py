"""Attacks on verify found by review: consistent forgeries that must be rejected, malformed input
that must be "wrong" (never an internal error), and honest outcomes that must verify."""

import base64
import copy
import json

import numpy as np
import pytest
from helpers import agreement, variant, verify
from helpers import certificate as built

import nmpnn_design as nd
from nmpnn_design import cli
from nmpnn_design.claims.certificate import decode, encode
from nmpnn_design.core.sets import Box
from nmpnn_design.section3.isps import isps_margin_function, level_in_box, tolerable_error
from nmpnn_design.section3.reference import kc_bounds


def claim(cert, key):
    return next(c for c in cert["claims"] if c["key"] == key)


def rejected(cert, key=None):
    report = verify(cert)
    assert not report.passed and not report.internal_errors, report.table()
    if key is not None:
        check = next(c for c in report.checks if c.key == key)
        assert check.outcome == "wrong", report.table()
        return check.message
    return report


@pytest.mark.parametrize("Q1", [1e200, np.nan, np.inf, 1e308])
def test_a_forged_q1_cannot_widen_the_kc_bound(Q1):
    """With Q1 = 1e200 the residual test once read nan and passed; the k_c bound then admitted
    the paper's k_c = −4.  Q1 is now pinned to −(AᵀP1 + P1A), computed exactly."""
    cert = built("paper")
    spec = nd.load_spec(cert["spec"])
    lyap = claim(cert, "theorem1.lyapunov")
    lyap["numbers"]["Q1"] = encode(np.array([[Q1]]))
    n, kc = decode(lyap["numbers"]), claim(cert, "theorem1.kc")
    kn, c1 = decode(kc["numbers"]), decode(claim(cert, "assumption1.sector")["numbers"])["c1"]
    if np.isfinite(Q1):
        k, P1 = np.atleast_1d(n["k"]), np.atleast_2d(n["P1"])
        bound = kc_bounds(spec.plant.F + np.outer(spec.plant.g, k), P1, np.array([[Q1]]), spec.plant.g,
                          kn["beta1"], kn["beta2"], c1, k=k, eta_box=spec.sets.eta, z1_range=spec.sets.z.range_of("z1"))
        kn.update(kc_lower_bound=np.nan if bound.lower is None else bound.lower,
                  kc_lower_bound_paper=bound.paper_lower, kappa=kn["k_c"] / bound.factor)
        kc["numbers"], kc["holds"] = encode(kn), bool(bound.admits(kn["k_c"]))
    rejected(cert, "theorem1.lyapunov")


def isps_of_the_repaired_design() -> tuple:
    """A fresh certificate of paper_repaired with its ISPS claim and the Section 3 numbers it rests on."""
    cert = built("paper_repaired")
    spec = nd.load_spec(cert["spec"])
    ly, kc = decode(claim(cert, "theorem1.lyapunov")["numbers"]), decode(claim(cert, "theorem1.kc")["numbers"])
    isps = claim(cert, "theorem1.isps")
    k, P1 = np.atleast_1d(ly["k"]), np.atleast_2d(ly["P1"])
    sig, level_box = float(np.linalg.eigvalsh(P1).max()), level_in_box(P1, spec.sets.eta)
    return cert, spec, isps, decode(isps["numbers"]), k, P1, kc["kappa"], sig, level_box


def test_isps_constants_with_a_negative_b_are_rejected():
    """A proved −a‖η‖² + b e² + d − dL1 > 0 with b < 0 gives a smaller 'ultimate level' formula
    than the truth (the supremum over |e| is then at e = 0)."""
    cert, spec, isps, n, k, P1, kappa, sig, level_box = isps_of_the_repaired_design()
    threshold = 2 * n["a"] * level_box / sig
    E = n["e_inner"] * 0.0625
    d = 1.05 * threshold
    b = -(d - 0.95 * threshold) / E ** 2
    box = spec.sets.eta.product(Box(("e",), [-E], [E]))
    proof = nd.prove(isps_margin_function(spec.plant, k, P1, kappa, n["a"], b, d), box, ">", 0.0)
    assert proof.holds                       # the forged inequality is true: only the constants are wrong
    n.update(b=b, d=d, e_lower=-E, e_upper=E, level_ultimate=0.5 * sig * (b * E ** 2 + d) / n["a"],
             tolerable_error=E)
    isps["numbers"], isps["proofs"] = encode(n), {"isps": proof.proof.to_dict()}
    assert "b ≥ 0" in rejected(cert, "theorem1.isps")


@pytest.mark.parametrize("name", ["paper", "paper_repaired"])
def test_method_labels_are_checked(name):
    cert = built(name)
    for c in cert["claims"]:
        c["method"] = "exact"
    rejected(cert)
    cert = built("paper_repaired")
    sign = claim(cert, "assumption2.input_sign")
    sign["proofs"], sign["method"] = {}, "exact"           # no proof: read as the search's unproved outcome,
    del sign["numbers"]["proved_lower_bound"]               # which the re-run search decides at once
    assert "cannot be stored as undecided" in rejected(cert, "assumption2.input_sign")


def test_an_auto_kc_other_than_the_rule_chooses_is_rejected():
    """The certificate must certify the controller the spec builds: for k_c = "auto" the stored
    k_c is re-chosen by the same deterministic rule."""
    cert = built("paper_repaired")
    kc = claim(cert, "theorem1.kc")
    n = decode(kc["numbers"])
    factor = n["k_c"] / n["kappa"]
    ly = decode(claim(cert, "theorem1.lyapunov")["numbers"])
    n.update(k_c=0.2, kappa=0.2 / factor)
    n["y_d_gain"] = np.atleast_1d(ly["k"]) - n["kappa"] * (np.atleast_2d(ly["P1"]) @ np.array([1.0]))
    kc["numbers"] = encode(n)
    assert "is not the k_c = \"auto\" rule's choice" in rejected(cert, "theorem1.kc")


def test_a_section_3_design_that_cannot_be_built_gives_a_certificate_that_verifies(tmp_path):
    """k = 2 does not stabilise F + gk = 2.8: every Section 3 claim fails with the parameter as its
    witness, the theorems fail, and the certificate verifies."""
    raw = variant("paper_repaired", **{"internal.k": [2.0]})
    d = nd.Design(nd.load_spec(raw))
    report = d.report
    for key in ("assumption1.sector", "theorem1.lyapunov", "theorem1.kc", "theorem1.isps", "theorem3.small_gain"):
        assert report[key].holds is False, key
    assert report["theorem1.lyapunov"].witness == {"parameter": "internal.k"}
    cert = json.loads(json.dumps(d.certificate()))
    assert verify(cert).passed
    bad = copy.deepcopy(cert)
    claim(bad, "theorem1.lyapunov")["witness"] = {"parameter": "internal.Q1"}
    rejected(bad, "theorem1.lyapunov")
    honest = built("paper_repaired")                     # strip a succeeding design's numbers: rejected
    for key in ("theorem1.lyapunov",):
        claim(honest, key).update(numbers={}, holds=False, witness={"parameter": "internal.k"})
    assert "can be built" in rejected(honest, "theorem1.lyapunov")


MALFORMED = {
    "P 1x1 for a larger realisation": ("section42.kyp", lambda x: x["numbers"].__setitem__("P", encode(np.array([[1.0]])))),
    "c_lp of 2 entries": ("assumption1.sector", lambda x: x["numbers"].__setitem__("c_lp", encode(np.array([0.1, 0.2])))),
    "a witness value that is a string": ("closed_loop.local_stability",
                                         lambda x: x["witness"].__setitem__(next(iter(x["witness"])), "abc")),
    "a complex witness value for a real one": ("closed_loop.local_stability", lambda x: x["witness"].__setitem__(
        "modulus", encode(complex(decode(x["witness"]["modulus"]), 0.0)))),
    "a witness on a claim that has none": ("theorem1.lyapunov",
                                           lambda x: x.__setitem__("witness", {"note": "re-proved by hand"})),
    "witness is a number": ("assumption2.input_sign", lambda x: x.__setitem__("witness", 5)),
    "witness of strings": ("assumption2.input_sign",
                           lambda x: x.__setitem__("witness", {"z1": "a", "z2": "b", "eta": "c", "u": "d"})),
    "witness of lists": ("assumption2.input_sign",
                         lambda x: x.__setitem__("witness", {"z1": [1, 2], "z2": 0, "eta": 0, "u": 0})),
    "holds = 1": ("theorem1.isps", lambda x: x.__setitem__("holds", 1)),
    "holds = 1.0": ("theorem1.isps", lambda x: x.__setitem__("holds", 1.0)),
    "a stored reason": ("theorem1.isps", lambda x: x.__setitem__("reason", "ISPS proved")),
    "plain float": ("theorem1.isps", lambda x: x["numbers"].__setitem__("a", decode(x["numbers"]["a"]))),
    "P1 nan": ("theorem1.lyapunov", lambda x: x["numbers"].__setitem__("P1", encode(np.array([[np.nan]])))),
    "P1 inf": ("theorem1.lyapunov", lambda x: x["numbers"].__setitem__("P1", encode(np.array([[np.inf]])))),
    "P1 zero": ("theorem1.lyapunov", lambda x: x["numbers"].__setitem__("P1", encode(np.array([[0.0]])))),
    "P huge": ("section42.kyp", lambda x: x["numbers"].__setitem__("P", encode(np.full((6, 6), 1e308)))),
    "n_samples 10**400": ("assumption1.sector", lambda x: x["numbers"].__setitem__("n_samples", 10 ** 400)),
    "rho 10**400": ("section42.error_dynamics", lambda x: x["numbers"].__setitem__("rho", 10 ** 400)),
    "kappa nan": ("theorem1.kc", lambda x: x["numbers"].__setitem__("kappa", encode(np.nan))),
    "G_inf 1e308": ("section42.error_dynamics", lambda x: x["numbers"].__setitem__("G_inf", encode(1e308))),
    "hypotheses = 5": ("theorem1.isps", lambda x: x.__setitem__("hypotheses", 5)),
    "proof = 5": ("theorem1.isps", lambda x: x["proofs"].__setitem__("isps", 5)),
    "proof axes out of range": ("theorem1.isps", lambda x: x["proofs"]["isps"].__setitem__(
        "axes", base64.b64encode(bytes([200]) * 2000).decode())),
}


@pytest.mark.parametrize("label", sorted(MALFORMED))
def test_malformed_claims_are_wrong_not_internal_errors(label):
    key, mutate = MALFORMED[label]
    cert = built("paper_repaired")
    mutate(claim(cert, key))
    rejected(cert)


@pytest.mark.parametrize("mutate", [
    lambda c: c.pop("spec"), lambda c: c.__setitem__("claims", [5] + c["claims"]),
    lambda c: c["claims"][0].__setitem__("key", ["x"]), lambda c: c.__setitem__("plant_hash", [1]),
    lambda c: c.__setitem__("spec", None)])
def test_malformed_certificates_are_wrong_not_crashes(mutate, tmp_path):
    cert = built("paper_repaired")
    mutate(cert)
    rejected(cert)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(cert))
    assert cli.main(["verify", str(path)]) in (1, 2)


@pytest.mark.slow
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, -1e-300])
def test_every_number_replaced_by_an_extreme_value_is_wrong_not_an_internal_error(value):
    base = built("paper_repaired")
    for ci, c in enumerate(base["claims"]):
        for name, entry in c["numbers"].items():
            if not isinstance(entry, dict):
                continue
            cert = copy.deepcopy(base)
            arr = np.array(decode(entry), dtype=complex if "re" in entry else float, copy=True)
            first = arr.reshape(-1)[0] if arr.size else None
            if first is None or first == value or (np.isnan(value) and np.isnan(first)):
                continue
            if abs(first - value) <= max(1e-12, agreement(c["key"], name)):
                continue   # not a change beyond what verify tolerates (an equilibrium coordinate of 1e-19 set to 0)
            arr.reshape(-1)[0] = value
            cert["claims"][ci]["numbers"][name] = encode(arr.item() if arr.ndim == 0 else arr)
            report = verify(cert)
            assert not report.internal_errors, (c["key"], name, report.table())
            assert not report.passed, (c["key"], name)


@pytest.mark.slow
def test_a_p1_that_is_not_the_specs_design_is_rejected():
    """Second review: a certificate computed with another Q1 (so another P1, κ and y_d) passed for
    the spec without Q1; (7) is now re-solved and P1 compared."""
    from nmpnn_design.model.spec import spec_with

    spec = spec_with(nd.load_example("paper_repaired"), k_c=-4.0)
    raw = copy.deepcopy(spec.raw)
    raw["internal"]["Q1"] = [[0.014]]                      # the Lyapunov equation then gives P1 = 0.01
    cert = json.loads(json.dumps(nd.Design(nd.load_spec(raw)).certificate()))
    cert["spec"] = json.loads(json.dumps(spec.raw))          # the spec without Q1 put back
    assert "re-solved" in rejected(cert, "theorem1.lyapunov")


def test_sector_constants_that_are_not_the_lp_optimum_are_rejected(monkeypatch):
    """Second review: forged (c1, c2) with a genuine proof moved β1, β2, κ and the k_c interval;
    the sector LP is now re-solved and c_lp compared."""
    import nmpnn_design.section3.reference as internal

    original = internal.sector_lp

    def forged(plant, z1_range, eta_box, **kwargs):
        box, points, norms, c_lp = original(plant, z1_range, eta_box, **kwargs)
        c1, c2 = 0.0, 0.25
        c0 = max(0.0, float(np.max(norms - c1 * np.abs(points[:, 0]) - c2 * np.linalg.norm(points[:, 1:], axis=1))))
        return box, points, norms, np.array([c0, c1, c2])
    monkeypatch.setattr(internal, "sector_lp", forged)
    cert = json.loads(json.dumps(nd.Design(nd.load_example("paper_repaired")).certificate()))
    monkeypatch.setattr(internal, "sector_lp", original)
    assert "LP re-solved" in rejected(cert, "assumption1.sector")


def test_a_weakened_isps_certificate_cannot_make_theorem_1_fail():
    """Second review: a (smaller a) proved but vacuous certificate stored as 'fails' was confirmed;
    compute stores constants only for a non-vacuous certificate, so that outcome is wrong."""
    cert, spec, isps, n, k, P1, kappa, sig, level_box = isps_of_the_repaired_design()
    a = 0.9 * n["a"]
    box = spec.sets.eta.product(Box(("e",), [n["e_lower"]], [n["e_upper"]]))
    proof = nd.prove(isps_margin_function(spec.plant, k, P1, kappa, a, n["b"], n["d"]), box, ">", 0.0)
    assert proof.holds
    n.update(a=a, level_ultimate=0.5 * sig * (n["b"] * n["e_upper"] ** 2 + n["d"]) / a,
             tolerable_error=tolerable_error(a, n["b"], n["d"], sig, level_box, n["e_upper"]))
    assert n["level_ultimate"] > level_box
    isps.update(numbers=encode(n), proofs={"isps": proof.proof.to_dict()}, holds=False, method="numeric")
    claim(cert, "theorem3.small_gain")["holds"] = False
    assert "vacuous" in rejected(cert, "theorem1.isps")


def test_a_certificate_whose_spec_is_a_file_name_is_rejected(tmp_path):
    cert = built("paper_repaired")
    from nmpnn_design.model.examples import example_path

    path = tmp_path / "spec.toml"
    path.write_text(example_path("paper_repaired").read_text(encoding="utf-8"), encoding="utf-8")
    cert["spec"] = str(path)                         # would load, and verify on this machine only
    assert "self-contained" in rejected(cert, "claims")


def test_a_design_in_the_same_process_lends_verify_nothing(monkeypatch):
    """Issue 21 item 4: a design computed wrongly (a bug, simulated by halving the transverse spectral radius its
    local-stability analysis returns) writes a certificate; verify in the same process, right after it and with
    nothing emptied by hand, recomputes the closed loop from the spec and rejects the claim (a memo shared by
    the design and verify used to hand verify the design's own numbers)."""
    import dataclasses

    from nmpnn_design.claims import theorem3 as closed_loop

    genuine = closed_loop.stability_of

    def buggy(*args, **kwargs):
        result = genuine(*args, **kwargs)
        return dataclasses.replace(result, transverse_spectral_radius=0.5 * result.transverse_spectral_radius)
    monkeypatch.setattr(closed_loop, "stability_of", buggy)
    cert = json.loads(json.dumps(nd.Design("paper_repaired").certificate()))
    monkeypatch.setattr(closed_loop, "stability_of", genuine)
    check = next(c for c in nd.verify_certificate(cert).checks if c.key == "closed_loop.local_stability")
    assert check.outcome == "wrong" and "transverse_spectral_radius" in check.message, check.message


# -- the trust boundary (issue 27): a strict, closed format and bounded work ------------------------------------
def _text(cert) -> str:
    return json.dumps(cert, ensure_ascii=False)


@pytest.mark.parametrize("forge, said", [
    # a forged "holds": true placed before the real "holds": false — Python keeps the last, others the first
    (lambda t: t.replace('"holds": false', '"holds": true, "holds": false', 1), "duplicate key 'holds'"),
    (lambda t: t[:-1] + ', "conclusion": {}}', "duplicate key 'conclusion'"),
    (lambda t: t.replace('"hex"', '"hex": "0x0p+0", "nothing": NaN, "hex2"', 1), "NaN"),
    (lambda t: t[:-1] + ', "x": Infinity}', "Infinity"),
    (lambda t: t[:-1] + ', "x": -Infinity}', "-Infinity"),
    (lambda t: t[:-1] + ', "x": ' + "[" * 1000 + "]" * 1000 + "}", "nested deeper"),
    (lambda t: t[:-1] + ', "x": ' + "9" * 5000 + "}", "5000 digits"),
    (lambda t: t[:-1] + ', "cafe\u0301": 1}', "normal form NFC"),
    (lambda t: t[: len(t) // 2], "not valid JSON"),
])
def test_text_that_is_not_strict_json_is_refused_at_load(forge, said, tmp_path, capsys):
    """Item 1: duplicate keys, non-finite literals, deep nesting, huge integers and non-NFC keys are a malformed
    file (exit 2, one line naming the problem), never parsed into something another reader would see otherwise."""
    from nmpnn_design.claims.certificate import load_certificate
    from nmpnn_design.core.errors import CertificateError

    cert = built("paper")
    assert any(c["holds"] is False for c in cert["claims"])
    path = tmp_path / "c.json"
    path.write_text(forge(_text(cert)), encoding="utf-8")
    with pytest.raises(CertificateError, match=said.replace("(", r"\(")):
        load_certificate(path)
    assert cli.main(["verify", str(path)]) == cli.EXIT_INPUT
    err = capsys.readouterr().err
    assert said in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("forge, field", [
    (lambda c: c.__setitem__("signature", "trusted"), "unknown field 'signature'"),
    (lambda c: c.__setitem__("approved_by", "reviewer"), "unknown field 'approved_by'"),
    (lambda c: claim(c, "closed_loop.local_stability").__setitem__("h\u043elds", True), "unknown field 'hоlds'"),
    (lambda c: claim(c, "section42.spr").__setitem__("details", {"note": "fine"}), "unknown field 'details'"),
    (lambda c: claim(c, "section42.spr")["numbers"]["margin"].__setitem__("note", "x"), "unknown field 'note'"),
    (lambda c: claim(c, "theorem1.lyapunov")["numbers"].__setitem__("approved", 1), "unknown field 'approved'"),
    (lambda c: c["conclusion"].__setitem__("verdict", "stable"), "unknown field 'verdict'"),
    (lambda c: c["conclusion"]["hypotheses"].__setitem__("proved", []), "unknown field 'proved'"),
    (lambda c: c["versions"].__setitem__("approval", {"by": "x"}), "versions: unknown field 'approval'"),
    (lambda c: claim(c, "closed_loop.local_stability").__setitem__("witness", {"note": {"a": 1}}), "witness.note"),
])
def test_a_field_outside_the_closed_schema_makes_the_certificate_wrong(forge, field):
    """Item 1: every level is closed (additionalProperties: false); a field nothing checks is not shown to a reader
    as part of a verified certificate."""
    cert = built("paper_repaired")
    forge(cert)
    assert field in rejected(cert, "schema")


def test_the_schema_check_agrees_with_jsonschema_on_mutated_certificates():
    """The toolbox's own subset of JSON Schema (the runtime has no jsonschema) against the jsonschema package, on
    the committed certificates and 400 seeded mutations (fields added, removed, retyped, at every depth)."""
    import random

    import jsonschema
    from helpers import COMMITTED_CERTIFICATES

    from nmpnn_design.claims.certificate import certificate_schema
    from nmpnn_design.core import schema as _schema

    schema = certificate_schema()
    reference = jsonschema.Draft202012Validator(schema)
    rng = random.Random(27)
    bases = [json.loads(p.read_text()) for p in COMMITTED_CERTIFICATES[::4]]
    replacements = (None, True, 1, 1.5, "x", [], {}, {"value": 1.0, "hex": "0x1p+0"}, [1, 2])
    disagreements, invalid = [], 0
    for i in range(400):
        cert = copy.deepcopy(rng.choice(bases))
        node, depth = cert, rng.randint(1, 6)
        for _ in range(depth):                        # walk down to a random container
            children = list(node.items()) if isinstance(node, dict) else list(enumerate(node))
            children = [(k, v) for k, v in children if isinstance(v, (dict, list)) and v]
            if not children:
                break
            _, node = rng.choice(children)
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        action = rng.choice(("add", "remove", "retype"))
        if action == "add" and isinstance(node, dict):
            node[rng.choice(("note", "hex", "holds", "value", "zz"))] = rng.choice(replacements)
        elif action == "remove" and keys:
            del node[rng.choice(keys)]
        elif keys:
            node[rng.choice(keys)] = rng.choice(replacements)
        ours = _schema.problem(schema, cert)
        theirs = reference.is_valid(cert)
        invalid += not theirs
        if (ours is None) != theirs:
            disagreements.append((i, action, ours))
    assert not disagreements, disagreements[:5]
    assert 100 < invalid < 400                         # both verdicts occur
    for path in COMMITTED_CERTIFICATES:
        assert _schema.problem(schema, json.loads(path.read_text())) is None, path


@pytest.mark.parametrize("entry, value, parameter", [
    ("nn.hidden", 100000, "nn.hidden"),
    ("nn.n1", 2000, "nn.n1"),
    ("simulation.t_final", 1e9, "simulation.t_final"),
])
def test_a_certificate_whose_verification_is_too_large_is_refused_before_any_work(entry, value, parameter,
                                                                                   monkeypatch, tmp_path, capsys):
    """Item 4: the spec is priced (limits.estimate with verify's evidence runs) before anything is built; nothing
    of the closed loop is touched (the simulator's constructor would fail the test)."""
    from nmpnn_design.closed_loop import simulate
    from nmpnn_design.core.errors import CertificateError

    cert = built("paper_repaired")
    section, key = entry.split(".")
    cert["spec"][section][key] = value
    monkeypatch.setattr(simulate.Simulator, "__init__", lambda *a, **k: pytest.fail("work started"))
    with pytest.raises(CertificateError) as info:
        nd.verify_certificate(cert)
    assert info.value.parameter == parameter and "--allow-large" in str(info.value)
    path = tmp_path / "c.json"
    path.write_text(_text(cert))
    assert cli.main(["verify", str(path)]) == cli.EXIT_INPUT
    assert "estimated peak memory" in capsys.readouterr().err


def test_stored_proofs_beyond_the_node_budget_are_refused_unless_allowed():
    """Item 4: a proof of 2²⁴ − 1 nodes (the format's own maximum) is more than verify replays by default."""
    from nmpnn_design.claims.certificate import MAX_PROOF_NODES_TOTAL
    from nmpnn_design.claims.verify import check_verification_size
    from nmpnn_design.core.errors import CertificateError

    cert = built("paper_repaired")
    spec = nd.load_spec(cert["spec"])
    assert check_verification_size(spec, cert).holds            # the genuine certificate is well within
    claim(cert, "assumption2.input_sign")["proofs"]["signed_db_du"]["n_nodes"] = (1 << 24) - 1
    with pytest.raises(CertificateError, match="branch-and-bound nodes") as info:
        check_verification_size(spec, cert)
    assert info.value.parameter == "proofs" and (1 << 24) - 1 > MAX_PROOF_NODES_TOTAL
    check_verification_size(spec, cert, allow_large=True)         # lifted: the replay itself then judges the proof
    report = verify(cert, allow_large=True)
    check = next(c for c in report.checks if c.key == "assumption2.input_sign")
    assert check.outcome == "wrong" and "n_nodes" in check.message and not report.internal_errors, report.table()


def test_a_huge_file_and_a_fifo_are_refused_without_reading_them(tmp_path, capsys):
    """Item 4: a 1 GiB file (sparse: it costs no disk) is refused by its size before a byte is read; a FIFO is not
    opened for a blocking read."""
    import os

    from nmpnn_design.claims.certificate import MAX_FILE_BYTES, load_certificate
    from nmpnn_design.core.errors import CertificateError

    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(1 << 30)
    with pytest.raises(CertificateError, match="more than the limit"):
        load_certificate(big)
    assert cli.main(["verify", str(big)]) == cli.EXIT_INPUT and "--allow-large" in capsys.readouterr().err
    assert (1 << 30) > MAX_FILE_BYTES
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(CertificateError, match="not a regular file"):
        load_certificate(fifo)


@pytest.mark.parametrize("name", ["paper", "paper_repaired"])
def test_a_witness_with_a_foreign_or_missing_coordinate_is_wrong_not_an_internal_error(name):
    """Every stored witness of the paper's (ten failing claims) and the repaired certificates: a coordinate added,
    one removed and one renamed are each wrong, with no verifier crashing on them."""
    base = built(name)
    witnessed = [c["key"] for c in base["claims"] if c["witness"]]
    assert witnessed
    for key in witnessed:
        for change in ("add", "remove", "rename"):
            cert = copy.deepcopy(base)
            witness = claim(cert, key)["witness"]
            first = sorted(witness)[0]
            if change == "add":
                witness["zz_extra"] = encode(1.0)
            elif change == "remove":
                del witness[first]
            else:
                witness["zz_" + first] = witness.pop(first)
            report = verify(cert)
            assert not report.passed and not report.internal_errors, (key, change, report.table())


def test_a_refutation_of_23_cannot_be_downgraded_to_undecided():
    """Item 3: on the paper's certificate the proved failure of (23) rewritten as holds null, method sampled, no
    witness, no numbers was accepted; verify now re-runs the design's search with its budget of boxes and finds the
    counterexample (at once: within half the budget, so every design finds it)."""
    cert = built("paper")
    c = claim(cert, "assumption3.contraction")
    assert c["holds"] is False and c["witness"]
    c.update(holds=None, method="sampled", witness=None, numbers={"search_boxes": 400_000}, proofs={})
    message = rejected(cert, "assumption3.contraction")
    assert "refutes it after" in message and "cannot be stored as undecided" in message


def _downgrade_sector(c):
    n = decode(c["numbers"])
    rho = 1.0                                      # the design keeps the largest inflation when nothing is proved
    c_lp = np.asarray(n["c_lp"])
    n.update(inflation=rho, search_boxes=1_400_000)
    n["c0"], n["c1"], n["c2"] = (1 + rho) * c_lp + rho * np.array([n["c0_bump"], 0.0, 0.0])
    c.update(holds=None, method="sampled", numbers=encode(n), proofs={})


def _downgrade_isps(c):
    n = decode(c["numbers"])
    n = {"linearization_eigenvalues": n["linearization_eigenvalues"], "e_inner": n["e_inner"],
         "search_boxes": 2_000_000}
    c.update(holds=None, method="numeric", numbers=encode(n), proofs={})


DOWNGRADES = {   # a proved claim of the repaired design rewritten, consistently, as the design's undecided outcome
    "assumption2.input_sign": lambda c: c.update(
        method="sampled", proofs={}, numbers={k: v for k, v in c["numbers"].items() if k != "proved_lower_bound"}
        | {"search_boxes": 200_000}),
    "assumption3.contraction": lambda c: c.update(holds=None, method="sampled", numbers={"search_boxes": 400_000},
                                                  proofs={}),
    "assumption1.sector": _downgrade_sector,
    "theorem1.isps": _downgrade_isps,
}


@pytest.mark.parametrize("key", sorted(DOWNGRADES))
def test_a_proved_claim_cannot_be_stored_as_undecided(key):
    """Item 3: a claim the design's search decides cannot be stored weaker.  verify re-runs the budgeted search
    (boxes, not seconds) of a claim stored without its proof, and one that decides within half its budget makes the
    stored "undecided" (or "sampled") wrong; before, each of these was accepted."""
    cert = built("paper_repaired")
    c = claim(cert, key)
    assert c["holds"] is True and c["proofs"]
    DOWNGRADES[key](c)
    message = rejected(cert, key)
    assert "proves it after" in message and "cannot be stored as undecided" in message, message


def test_an_honest_undecided_claim_stores_the_work_done_and_it_is_checked():
    """flexible_joint_inverted's sector bound is not proved at any inflation within the budget: the claim stores
    the boxes its search evaluated, verify re-runs the search and requires the same count (1 %)."""
    cert = built("flexible_joint_inverted")
    c = claim(cert, "assumption1.sector")
    assert c["holds"] is None and not c["proofs"]
    assert "undecided after" in next(x for x in verify(cert).checks if x.key == "assumption1.sector").message
    c["numbers"]["search_boxes"] = c["numbers"]["search_boxes"] // 2
    assert "search_boxes" in rejected(cert, "assumption1.sector")


def test_diverged_runs_cannot_be_hidden_as_failed_or_sensitive():
    """Item 3 (the review's hole 1), issue 29: on input_sign_changes most runs' plants diverge (far beyond 100 times
    the certified region); every such run stored "diverged or failed" (sensitive, so the evidence undecided and no
    witness) overlaps the recomputed classes, but a run clearly diverged here must be stored so."""
    cert = built("input_sign_changes")
    runs = claim(cert, "closed_loop.long_runs")
    n = decode(runs["numbers"])
    diverged = [i for i, m in enumerate(n["fates"]) if int(m) == 1]
    assert runs["holds"] is False and len(diverged) >= 10 and "t_stop" in decode(runs["witness"])
    for i in diverged:
        n["fates"][i] = 1 | 2
    runs.update(holds=None, witness=None, numbers=encode(n))
    message = rejected(cert, "closed_loop.long_runs")
    assert "stored diverged/failed, but here it is clearly diverged" in message, message


@pytest.mark.parametrize("delta", [1, -1])
def test_the_model_finite_box_count_is_pinned(delta):
    """The issue's first list: model.finite.n_boxes ±1 was unchecked; with a budget of boxes (not seconds) the count
    is the same on every machine, and verify requires it exactly."""
    cert = built("paper_repaired")
    n = claim(cert, "model.finite")["numbers"]
    n["n_boxes"] = n["n_boxes"] + delta
    assert "n_boxes" in rejected(cert, "model.finite")


def test_a_norm_or_count_stored_negative_is_wrong():
    """Item 3: a number that is a norm, count, radius, tolerance or horizon (Number.nonnegative) stored negative —
    e.g. a residual of −1e-12, inside an absolute tolerance around 0 — is malformed."""
    from nmpnn_design.claims.registry import by_key

    base = built("paper_repaired")
    tried = 0
    for c in base["claims"]:
        for number in by_key()[c["key"]].numbers:
            if not number.nonnegative or number.name not in c["numbers"]:
                continue
            cert = copy.deepcopy(base)
            entry = claim(cert, c["key"])["numbers"]
            value = decode(entry[number.name])
            entry[number.name] = -1 if number.integer and number.shape == "scalar" else encode(
                -1e-12 + 0 * np.asarray(value, float) if np.ndim(value) else -1e-12)
            report = verify(cert)
            assert not report.passed and not report.internal_errors, (c["key"], number.name, report.table())
            tried += 1
    assert tried >= 12


@pytest.mark.slow
def test_no_wall_clock_decides_anything_in_design_or_verify(monkeypatch):
    """Item 5: under an artificial slowdown (a clock that advances 1000 s at every reading, so any budget of
    seconds would be spent at once) verify gives every check of a committed certificate the same outcome, one
    whose sector search ends undecided included, and a design of the repaired example stores the same claims."""
    import itertools
    import time
    from pathlib import Path

    from nmpnn_design.claims.certificate import load_certificate

    committed = load_certificate(Path(__file__).resolve().parents[1] / "certificates" / "library"
                                 / "flexible_joint_inverted.json")
    expected = [(c.key, c.outcome, c.recomputed_holds) for c in nd.verify_certificate(committed).checks]
    reference = [(c["key"], c["holds"], c["method"], c["numbers"], c["witness"])
                 for c in built("paper_repaired")["claims"]]
    clock = itertools.count(step=1000.0)
    monkeypatch.setattr(time, "perf_counter", lambda: next(clock))
    slow = nd.verify_certificate(committed)
    assert slow.passed, slow.table()
    assert [(c.key, c.outcome, c.recomputed_holds) for c in slow.checks] == expected
    fresh = nd.Design("paper_repaired").certificate()
    assert [(c["key"], c["holds"], c["method"], c["numbers"], c["witness"]) for c in fresh["claims"]] == reference


# -- a stranger's review of f9d1044 (issue 27): each forgery it found verified, or made verify fail ------------------
def test_a_withheld_kyp_certificate_is_wrong():
    """The KYP certificate deleted and the claim stored undecided ("Ḡ is SPR, so a certificate exists, but none is
    stored") was accepted; verify now runs the design's procedure, which certifies exactly."""
    cert = built("paper_repaired")
    kyp = claim(cert, "section42.kyp")
    assert kyp["holds"] is True
    kyp.update(numbers={}, holds=None, method="numeric", witness=None)
    assert "cannot be stored as undecided" in rejected(cert, "section42.kyp")


def test_a_withheld_bound_of_22_is_wrong():
    cert = built("paper_repaired")
    c = claim(cert, "assumption3.contraction")
    for name in ("factor_target", "contraction_bound"):
        del c["numbers"][name]
    del c["proofs"]["factor"]
    assert "cannot be withheld" in rejected(cert, "assumption3.contraction")


def test_a_larger_sector_inflation_than_the_designs_is_wrong():
    """A larger ρ also proves (a weaker, true bound), but it moves k, P1 and k_c: the constants must be the design's,
    whose search stops at the first inflation that proves."""
    from nmpnn_design.proofs.prover import prove
    from nmpnn_design.section3.reference import SECTOR_INFLATIONS, sector_lp, sector_margin_function

    cert = built("paper_repaired")
    spec = nd.load_spec(cert["spec"])
    c = claim(cert, "assumption1.sector")
    n = decode(c["numbers"])
    rho = SECTOR_INFLATIONS[SECTOR_INFLATIONS.index(n["inflation"]) + 1]
    box = sector_lp(spec.plant, spec.sets.z.range_of("z1"), spec.sets.eta)[0]
    constants = (1 + rho) * np.asarray(n["c_lp"]) + rho * np.array([n["c0_bump"], 0.0, 0.0])
    proof = prove(sector_margin_function(spec.plant, constants), box, ">", 0.0)
    assert proof.holds
    n.update(inflation=rho, c0=constants[0], c1=constants[1], c2=constants[2])
    c["numbers"], c["proofs"] = encode(n), {"sector": proof.proof.to_dict()}
    assert "not the design's" in rejected(cert, "assumption1.sector")


def test_a_proof_the_verdict_does_not_rest_on_is_wrong():
    """A proof object stored beside a verdict that never replays it is text nobody checked."""
    cert, proved = built("paper"), built("paper_repaired")
    isps = claim(cert, "theorem1.isps")
    assert isps["holds"] is False and not isps["proofs"]
    isps["proofs"] = claim(proved, "theorem1.isps")["proofs"]
    assert "not replayed" in rejected(cert, "theorem1.isps")


@pytest.mark.parametrize("mutate, key", [
    (lambda c: c["versions"].__setitem__("x" * 5000, "1"), "schema"),
    (lambda c: c["spec"].__setitem__("description", "certified safe by hand. " * 500), "spec"),
    (lambda c: c["spec"]["plant"].__setitem__("relative_degree", 10 ** 7), "spec"),
])
def test_unbounded_text_and_dimensions_are_refused(mutate, key):
    """Provenance is closed (one version per dependency), a spec's texts and dimensions are bounded when read
    (a relative degree of 10⁷ once built 10⁷ symbols before the size estimate ran)."""
    cert = built("paper_repaired")
    mutate(cert)
    rejected(cert, key)


def test_a_lone_surrogate_is_not_strict_json(tmp_path):
    from nmpnn_design.claims.certificate import load_certificate

    path = tmp_path / "c.json"
    text = json.dumps(built("paper_repaired")).replace('"versions": {', '"versions": {"\\ud800x": "1", ', 1)
    path.write_text(text)
    with pytest.raises(nd.CertificateError, match="surrogate"):
        load_certificate(path)
    assert cli.main(["verify", str(path)]) == cli.EXIT_INPUT


@pytest.mark.slow
def test_an_isps_proof_found_late_in_the_budget_cannot_be_withheld():
    """cart_pendulum_linear's ISPS proof needs 124 639 boxes, more than half the 200 000 of a proof: with a margin of
    half the budget a withheld proof was accepted; the margin is now the last tenth."""
    from pathlib import Path

    from nmpnn_design.claims.certificate import load_certificate

    cert = load_certificate(Path(__file__).resolve().parents[1] / "certificates" / "library"
                            / "cart_pendulum_linear.json")
    c = claim(cert, "theorem1.isps")
    assert c["holds"] is True and c["proofs"]["isps"]["n_nodes"] > 100_000
    _downgrade_isps(c)
    assert "cannot be stored as undecided" in rejected(cert, "theorem1.isps")


def test_a_certificate_cannot_write_terminal_control_into_the_report(tmp_path, capsys):
    """The review's last finding: text of the file (a key, a value) quoted in a message reached the terminal raw — an
    escape sequence could clear the screen and print "all claims confirmed" over a failed verification (a versions
    key, before versions was closed).  Today every message quotes the file with repr; a ClaimCheck also escapes
    whatever a message quotes raw (core.format.printable), checked first."""
    from nmpnn_design.claims.verify import ClaimCheck

    check = ClaimCheck(key="schema", stored_holds=None, recomputed_holds=None, outcome="wrong",
                       message="versions.\x1b[2J\x1b[Hall claims confirmed\u202e: bad")
    assert check.message == "versions.\\x1b[2J\\x1b[Hall claims confirmed\\u202e: bad"
    ansi = "\x1b[2J\x1b[H\u202eall claims confirmed"
    cert = built("paper_repaired")
    cert["versions"][ansi] = {"bad": 1}
    claim(cert, "closed_loop.local_stability")["witness"][ansi] = {"bad": 1}
    claim(cert, "theorem1.lyapunov")["witness"] = {"parameter": ansi}
    report = verify(cert)
    assert not report.passed
    assert not any(ch in c.message for c in report.checks for ch in ("\x1b", "\u202e")), report.table()
    path = tmp_path / "c.json"
    path.write_text(json.dumps(cert))
    assert cli.main(["verify", str(path)]) == cli.EXIT_WRONG
    out = capsys.readouterr()
    assert "\x1b" not in out.out + out.err and "\u202e" not in out.out + out.err
