"""The claims registry: one definition per claim, hypotheses as logic, fresh certificates that
verify, the generated docs and JSON Schema, and the Design session that computes each artifact once."""

import dataclasses
import json
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import tomllib
from helpers import design, verify

import nmpnn_design as nd
from nmpnn_design.claims.base import Claim, ClaimDef, Mismatch, Number
from nmpnn_design.claims.certificate import certificate_schema
from nmpnn_design.claims.registry import KINDS, REGISTRY, by_key, conclude, graph

ROOT = Path(__file__).resolve().parents[1]
THEOREM_LEVEL = ("theorem1.isps", "theorem2.tracking", "theorem3.small_gain")


def test_the_registry_is_ordered_and_every_conclusion_has_hypotheses():
    keys = [d.key for d in REGISTRY]
    assert len(keys) == len(set(keys)) and set(THEOREM_LEVEL) <= set(keys)
    for i, d in enumerate(REGISTRY):
        assert d.kind in KINDS and d.title and d.method
        assert set(d.hypotheses) <= set(keys[:i]), d.key          # hypotheses come first
        if d.kind == "conclusion":
            assert d.hypotheses, d.key
        if d.kind == "hypothesis":                                  # rests on nothing but a finite model
            assert set(d.hypotheses) <= {"model.finite"}, d.key
        assert len({n.name for n in d.numbers}) == len(d.numbers)
    assert graph()["theorem3.small_gain"] == ["theorem1.isps", "theorem2.tracking"]
    assert "assumption2.input_sign" in graph()["theorem2.tracking"]


def _claim(holds, method="exact", key="x"):
    return Claim(key=key, title=key, kind="hypothesis", holds=holds, method=method, reason=f"{key} reason")


@pytest.mark.parametrize("own, hyps, expected", [
    (True, (True, True), True), (True, (True, False), False), (True, (None, True), None),
    (True, (None, False), False), (False, (True, True), False), (None, (True, True), None),
    (False, (None,), False), (True, (), True)])
def test_the_hypothesis_logic_is_a_truth_table(own, hyps, expected):
    earlier = {f"h{i}": _claim(h, key=f"h{i}") for i, h in enumerate(hyps)}
    holds, method, reason = conclude(own, "exact", "own", tuple(earlier), earlier)
    assert holds is expected
    if False in hyps:
        assert "fails" in reason and "h" + str(hyps.index(False)) in reason


def test_a_conclusion_is_as_weak_as_its_weakest_hypothesis():
    earlier = {"a": _claim(True, "proved", "a"), "b": _claim(True, "sampled", "b")}
    assert conclude(True, "exact", "own", ("a", "b"), earlier)[1] == "sampled"
    assert conclude(True, "exact", "own", ("a",), earlier)[1] == "proved"


def test_the_schema_of_numbers_is_enforced():
    class Toy(ClaimDef):
        key, title = "toy.claim", "a toy"
        numbers = (Number("x"), Number("M", "(n, n)"), Number("k", integer=True), Number("o", optional=True))

    toy = Toy()
    toy.check_schema({"x": 1.0, "M": [[1.0]], "k": 2})
    for bad in ({"x": 1.0, "M": [[1.0]]}, {"x": 1.0, "M": [[1.0]], "k": 2, "y": 3.0},
                {"x": [1.0], "M": [[1.0]], "k": 2}, {"x": 1.0, "M": [1.0], "k": 2},
                {"x": 1.0, "M": [[1.0]], "k": 2.5}, {"x": "one", "M": [[1.0]], "k": 2},
                {"x": True, "M": [[1.0]], "k": 2}):
        with pytest.raises(Mismatch):
            toy.check_schema(bad)


def test_every_computed_claim_fits_its_schema(example_name):
    for claim in design(example_name).claims:
        by_key()[claim.key].check_schema(claim.numbers)
        assert set(claim.proofs) <= set(by_key()[claim.key].proofs)
        assert claim.method in ("exact", "proved", "sampled", "numeric")


def test_fresh_certificates_of_every_example_verify(example_name):
    report = verify(json.loads(json.dumps(design(example_name).certificate())))
    assert report.passed, report.table()


@pytest.mark.slow
def test_a_design_whose_proofs_ran_out_of_budget_is_undecided_and_verify_says_the_default_budget_decides():
    """With one box per branch and bound, Assumptions 2-3 are still proved (one box suffices: ∂b/∂u and ∂b̂/∂u are
    constant), but the sector bound is undecided and Theorems 1 and 3 with it: honest for that budget.  verify re-runs
    the search with the toolbox's budget (prover.PROOF_BOXES), which proves the sector bound, so the certificate
    is wrong there (documented: Design's proof_boxes is for exploration; a certificate is the default
    procedure's)."""
    d = nd.Design("paper_repaired", proof_boxes=1)
    report = d.report
    assert report["assumption2.input_sign"].method == report["assumption3.contraction"].method == "proved"
    assert report["assumption1.sector"].holds is None and report["assumption1.sector"].numbers["search_boxes"] > 0
    for key in ("theorem1.isps", "theorem3.small_gain"):          # the theorems that rest on (2)
        assert report[key].holds is None, key
    verification = verify(json.loads(json.dumps(d.certificate())))
    sector = next(c for c in verification.checks if c.key == "assumption1.sector")
    assert not verification.passed and not verification.internal_errors
    assert sector.outcome == "wrong" and "proves it after" in sector.message, verification.table()


def test_no_theorem_holds_while_assumption_2_fails():
    """paper_affine (db/du = 1 - exp(-z1^2) vanishes at z1 = 0) and a plant whose db/du = z1 + 0.1
    changes sign: Theorems 2 and 3 fail *because* Assumption 2 fails, whatever their own check says."""
    for d in (design("paper_affine"), design("input_sign_changes")):
        claims = d.report
        assert claims["assumption2.input_sign"].holds is False
        for key in ("theorem2.tracking", "theorem3.small_gain"):
            assert claims[key].holds is False, (d.spec.name, key)
        assert "assumption2.input_sign" in claims["theorem2.tracking"].reason
    # on the sign-changing plant Theorem 3's own small-gain computation succeeds: only the logic stops it
    sign = design("input_sign_changes").report
    assert sign["theorem1.isps"].holds is True and "(56) holds" in sign["theorem3.small_gain"].reason


def test_the_repaired_design_holds_everywhere_and_the_paper_fails_where_the_errata_say(repaired_design,
                                                                                        paper_design):
    # every hypothesis and conclusion of the paper holds on the repaired design ...
    assert all(c.holds for c in repaired_design.claims if c.kind in ("hypothesis", "conclusion"))
    # ... but the toolbox finds its equilibrium nearest the initial weights (φ = φ0⁺) unstable, the runs drift
    # (φ ~ t^0.7), and from a corner of the certified region the plant escapes (issue 29): Theorem 3 is contradicted
    report = repaired_design.report
    assert report["closed_loop.local_stability"].holds is False
    runs = report["closed_loop.long_runs"]
    assert runs.holds is False and "drifting" in runs.reason and "(corner) diverged" in runs.reason
    verdict = report["closed_loop.verdict"]
    assert verdict.holds is False and verdict.numbers["paper_contradicted"] == 1
    failing = {c.key for c in paper_design.claims if c.holds is False}
    assert failing == {"assumption3.contraction", "theorem1.kc", "theorem1.isps", "section42.spr",
                       "section42.kyp", "theorem2.tracking", "theorem3.small_gain", "closed_loop.local_stability",
                       "closed_loop.long_runs", "closed_loop.verdict"}
    assert paper_design.report["closed_loop.verdict"].numbers["paper_contradicted"] == 0   # Theorem 3 fails


def test_claims_speak_the_verdict_protocol(repaired_design):
    claim = repaired_design.report["theorem1.isps"]
    assert "\n" not in repr(claim) and "holds" in repr(claim) and len(repr(claim)) < 200
    assert "holds" in claim._repr_html_() and claim.to_dict()["hypotheses"] == list(claim.hypotheses)
    assert "holds" in repaired_design.report._repr_html_() and "\n" not in repr(repaired_design.report)
    with pytest.raises(Exception):
        claim.holds = False                        # frozen


def test_the_claims_table_and_the_json_schema_are_generated_from_the_registry():
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import regenerate
    finally:
        sys.path.pop(0)
    assert regenerate.main(["--check"]) == 0, "run python docs/regenerate.py"
    for d in REGISTRY:
        assert f"`{d.key}`" in (ROOT / "docs" / "certificate.md").read_text(encoding="utf-8")


def test_fresh_and_committed_certificates_match_the_json_schema(example_name):
    validator = jsonschema.Draft202012Validator(certificate_schema())
    validator.validate(json.loads(json.dumps(design(example_name).certificate())))
    for path in (ROOT / "certificates").glob("*.json"):
        validator.validate(json.loads(path.read_text(encoding="utf-8")))
    bad = json.loads(json.dumps(design(example_name).certificate()))
    next(c for c in bad["claims"] if c["key"] == "assumption1.stabilizability")["numbers"]["F"] = 1.0
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(bad)


@pytest.mark.slow
def test_a_design_computes_each_artifact_once(monkeypatch):
    import nmpnn_design.controller.build as controller
    import nmpnn_design.section3.reference as internal

    calls = {"design_internal": 0, "build_controller": 0}

    def counted(module, name):
        original = getattr(module, name)

        def wrapper(*args, **kwargs):
            calls[name] += 1
            return original(*args, **kwargs)
        monkeypatch.setattr(module, name, wrapper)
    counted(internal, "design_internal")
    counted(controller, "build_controller")
    d = nd.Design("paper_repaired")
    d.certificate()
    d.controller()
    d.simulator()
    d.controller("delayed")
    d.report, d.claims, d.certificate()
    assert calls == {"design_internal": 1, "build_controller": 1}
    d.controller("implicit")
    assert calls == {"design_internal": 1, "build_controller": 2}


@pytest.mark.slow
def test_the_main_job_designs_once_and_builds_one_controller(monkeypatch, tmp_path):
    import nmpnn_design.controller.build as controller
    import nmpnn_design.section3.reference as internal

    calls = {"design_internal": 0, "build_controller": 0, "check_bhat": 0}
    for module, name in ((internal, "design_internal"), (controller, "build_controller"),
                         (controller, "check_bhat")):
        original = getattr(module, name)

        def wrapper(*args, _original=original, _name=name, **kwargs):
            calls[_name] += 1
            return _original(*args, **kwargs)
        monkeypatch.setattr(module, name, wrapper)
    result = nd.run_main_job(nd.Design("paper"), tmp_path, basin_points=2, t_final=0.5)
    # the design builds one controller for all its claims, figures and exports; the re-verification of the
    # certificate builds its own (it shares nothing with the design, issue 21) and never redoes Section 3
    assert result.holds and calls == {"design_internal": 1, "build_controller": 2, "check_bhat": 2}
    assert all(p.exists() for p in result.files)


def test_the_public_api():
    for name in nd.__all__:
        assert getattr(nd, name) is not None, name
    for name in ("load_spec", "load_example", "Design", "NormalFormPlant", "Box", "spr_test",
                 "kyp_certificate", "build_controller", "Simulator", "sweep", "verify_certificate", "prove",
                 "replay_proof", "run_main_job"):
        assert name in nd.__all__
    with pytest.raises(AttributeError):
        nd.no_such_thing


def test_every_module_declares_its_public_names():
    import importlib
    import pkgutil

    for info in pkgutil.walk_packages(nd.__path__, "nmpnn_design."):
        module = importlib.import_module(info.name)
        assert isinstance(getattr(module, "__all__", None), (list, tuple)), info.name
        for name in module.__all__:
            assert hasattr(module, name), f"{info.name}.{name}"


def test_every_public_function_class_and_method_is_documented():
    """Issue 28 item 2: every name of ``nd.__all__`` and every public method and property of its classes has a
    docstring."""
    import inspect

    missing = []
    for name in nd.__all__:
        obj = getattr(nd, name)
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(member, (staticmethod, classmethod)):
                    member = member.__func__
                function = member.fget if isinstance(member, property) else getattr(member, "func", member)
                if (callable(function) or isinstance(member, property)) and not (function.__doc__ or "").strip():
                    missing.append(f"{name}.{attr}")
        elif callable(obj) and not (obj.__doc__ or "").strip():
            missing.append(name)
    assert not missing, missing


def test_the_api_accepts_what_its_siblings_accept(tmp_path):
    """Issue 28 item 2: a spec dict for Design, x0 by state name for nlsys_response (as for Simulator.run), ax / fig
    for Design.fig2, an unknown example name answered with the valid ones, and reprs that show which side of 1 a
    number near 1 lies on."""
    import matplotlib.pyplot as plt

    from nmpnn_design.closed_loop.local_stability import LocalStability
    from nmpnn_design.core.errors import InputError
    from nmpnn_design.model.examples import EXAMPLES, example_path

    raw = tomllib.loads(example_path("paper_repaired").read_text())
    d = nd.Design(raw)
    assert d.spec.name == nd.load_example("paper_repaired").name
    sim = design("paper_repaired").simulator("delayed")
    by_name = nd.nlsys_response(sim, {"z1": 0.05, "z2": 0, "eta": 0.02}, law="L", t_final=0.05)
    by_vector = nd.nlsys_response(sim, [0.05, 0.0, 0.02], law="L", t_final=0.05, model=by_name["model"])
    np.testing.assert_array_equal(by_name["x"], by_vector["x"])
    with pytest.raises(InputError) as exc:
        nd.nlsys_response(sim, {"zz": 1.0}, t_final=0.05)
    assert exc.value.parameter == "x0" and "z1" in str(exc.value)
    fig = plt.figure()
    assert design("paper_repaired").fig2(t_final=0.2, fig=fig).figure is fig
    _, axes = plt.subplots(2, 2)
    drawn = design("paper_repaired").fig2(t_final=0.2, ax=axes)
    assert drawn.figure is axes[0, 0].figure
    plt.close("all")
    with pytest.raises(InputError) as exc:
        nd.Design("papr")
    assert all(name in str(exc.value) for name in EXAMPLES)
    stability = design("paper_repaired").local_stability
    near_one = dataclasses.replace(stability, transverse_spectral_radius=0.99999996)
    assert "0.99999996" in repr(near_one) and isinstance(near_one, LocalStability)
