"""Attacks on verify found by review: consistent forgeries that must be rejected, malformed input
that must be "wrong" (never an internal error), and honest outcomes that must verify."""

import base64
import copy
import json

import numpy as np
import pytest

import nmpnn_design as nd
from helpers import agreement, certificate as built, variant, verify
from nmpnn_design import cli
from nmpnn_design.certificate import decode, encode
from nmpnn_design.internal import kc_bounds
from nmpnn_design.isps import isps_margin_function, level_in_box, tolerable_error
from nmpnn_design.sets import Box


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
    sign["proofs"], sign["method"] = {}, "exact"
    del sign["numbers"]["proved_lower_bound"]
    assert "method" in rejected(cert, "assumption2.input_sign")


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
    "witness is a number": ("assumption2.input_sign", lambda x: x.__setitem__("witness", 5)),
    "witness of strings": ("assumption2.input_sign",
                           lambda x: x.__setitem__("witness", {"z1": "a", "z2": "b", "eta": "c", "u": "d"})),
    "witness of lists": ("assumption2.input_sign",
                         lambda x: x.__setitem__("witness", {"z1": [1, 2], "z2": 0, "eta": 0, "u": 0})),
    "holds = 1": ("theorem1.isps", lambda x: x.__setitem__("holds", 1)),
    "holds = 1.0": ("theorem1.isps", lambda x: x.__setitem__("holds", 1.0)),
    "reason = None": ("theorem1.isps", lambda x: x.__setitem__("reason", None)),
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
    from nmpnn_design.simulate import spec_with

    spec = spec_with(nd.load_example("paper_repaired"), k_c=-4.0)
    raw = copy.deepcopy(spec.raw)
    raw["internal"]["Q1"] = [[0.014]]                      # the Lyapunov equation then gives P1 = 0.01
    cert = json.loads(json.dumps(nd.Design(nd.load_spec(raw)).certificate()))
    cert["spec"] = json.loads(json.dumps(spec.raw))          # the spec without Q1 put back
    assert "re-solved" in rejected(cert, "theorem1.lyapunov")


def test_sector_constants_that_are_not_the_lp_optimum_are_rejected(monkeypatch):
    """Second review: forged (c1, c2) with a genuine proof moved β1, β2, κ and the k_c interval;
    the sector LP is now re-solved and c_lp compared."""
    import nmpnn_design.internal as internal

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
    from nmpnn_design.examples import example_path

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

    from nmpnn_design.claims import closed_loop

    genuine = closed_loop.stability_of

    def buggy(*args, **kwargs):
        result = genuine(*args, **kwargs)
        return dataclasses.replace(result, transverse_spectral_radius=0.5 * result.transverse_spectral_radius)
    monkeypatch.setattr(closed_loop, "stability_of", buggy)
    cert = json.loads(json.dumps(nd.Design("paper_repaired").certificate()))
    monkeypatch.setattr(closed_loop, "stability_of", genuine)
    check = next(c for c in nd.verify_certificate(cert).checks if c.key == "closed_loop.local_stability")
    assert check.outcome == "wrong" and "transverse_spectral_radius" in check.message, check.message
