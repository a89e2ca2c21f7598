"""The toolbox's own claims on the closed loop (issue 12 items 4–5): local stability of the sampled-data
loop, simulation evidence, and the verdict set against Theorem 3, in designs and in certificates.

References: the eigenvalue's rate log|λ|/Td and the discrete/continuous correspondence by hand; an
independent long simulation (tighter tolerances) from the stored witness; the counts of the evidence
re-derived from the stored runs' outcomes; forged numbers, counts and conclusions rejected by verify.
"""

import copy
import json
import math

import numpy as np
import pytest
from helpers import certificate as built
from helpers import design, verify

import nmpnn_design as nd
from nmpnn_design.claims.certificate import decode, encode
from nmpnn_design.claims.theorem3 import EVIDENCE_HORIZON, EVIDENCE_RUNS, certified_region
from nmpnn_design.closed_loop.basins import classify, evidence_initial_conditions
from nmpnn_design.closed_loop.options import SimulationOptions


def claim(cert, key):
    return next(c for c in cert["claims"] if c["key"] == key)


def rejected(cert, key):
    report = verify(cert)
    assert not report.passed and not report.internal_errors, report.table()
    check = next(c for c in report.checks if c.key == key)
    assert check.outcome == "wrong", report.table()
    return check.message


def test_evidence_initial_states_are_the_origin_x0_and_seeded_points_of_the_box():
    box = certified_region(design("paper_repaired").spec)
    ics = evidence_initial_conditions(box, 12, x0=[0.2, 0.0, 0.1], seed=0)
    assert ics.shape == (12, 3) and np.array_equal(ics[0], np.zeros(3)) and np.array_equal(ics[1], [0.2, 0.0, 0.1])
    assert bool(np.all(box.contains(ics)))
    np.testing.assert_array_equal(ics, evidence_initial_conditions(box, 12, x0=[0.2, 0.0, 0.1], seed=0))
    outside = evidence_initial_conditions(box, 3, x0=[9.0, 0.0, 0.0])     # x0 outside the region: not used
    assert not np.any(outside[:, 0] == 9.0)


@pytest.mark.slow
def test_relative_degree_3_contradicts_theorem_3_with_a_witness():
    """The plant of the issue: every paper claim holds, yet the loop is locally unstable and the run from
    the origin diverges — the certificate must say that Theorem 3 is contradicted, never "stable"."""
    d = design("relative_degree_3")
    report = d.report
    assert all(c.holds for c in report.claims if c.kind in ("hypothesis", "conclusion"))
    local = report["closed_loop.local_stability"]
    assert local.holds is False
    w = local.witness
    lam = complex(w["eigenvalue_re"], w["eigenvalue_im"])
    assert abs(lam) == pytest.approx(w["modulus"], rel=1e-12) and abs(lam) > 1
    assert w["rate"] == pytest.approx(math.log(abs(lam)) / d.spec.nn.Td, rel=1e-9)
    runs = report["closed_loop.simulations"]
    assert runs.holds is False and runs.numbers["diverged"] >= 1 and runs.numbers["n_runs"] == EVIDENCE_RUNS
    verdict = report["closed_loop.verdict"]
    assert verdict.holds is False and verdict.numbers["paper_contradicted"] == 1
    assert "CONTRADICTED" in verdict.reason
    cert = d.certificate()
    assert cert["conclusion"]["paper_contradicted"] is True and "CONTRADICTED" in cert["conclusion"]["statement"]
    # the witness run, re-run independently with tolerances 100x tighter, diverges too
    x0 = {name: runs.witness[name] for name in d.plant.state_names}
    tight = d.simulate("L+ad-R", x0=x0, t_final=max(EVIDENCE_HORIZON, d.spec.simulation.t_final),
                       options=SimulationOptions(rtol=1e-10, atol=1e-12))
    assert classify(tight) == "diverged" and tight.t_stop == pytest.approx(runs.witness["t_stop"], abs=0.5)


@pytest.mark.slow
def test_a_plant_where_everything_holds_gets_a_stable_verdict():
    report = design("boost_converter").report
    assert report.holds is True
    assert report["closed_loop.verdict"].numbers["paper_contradicted"] == 0
    assert report["closed_loop.local_stability"].numbers["transverse_spectral_radius"] < 1


def test_the_repaired_design_is_locally_unstable_but_bounded_and_the_theorem_not_contradicted(repaired_design):
    """c0 > 0: Theorem 3 concludes ultimate boundedness only; a Lyapunov-unstable equilibrium whose runs
    stay bounded does not contradict it.  The counts are the runs' outcomes."""
    report = repaired_design.report
    runs = report["closed_loop.simulations"]
    counts = runs.numbers
    labels = ("converged", "bounded", "diverged", "failed", "sensitive")
    assert sum(counts[o] for o in labels) == counts["n_runs"] == len(counts["fates"])
    evidence = repaired_design.evidence
    assert [counts[o] for o in labels] == [evidence.outcomes.count(o) for o in labels]
    assert report["assumption1.sector"].numbers["c0"] > 0
    assert report["closed_loop.verdict"].numbers["paper_contradicted"] == 0


@pytest.mark.parametrize("forge", ["spectral_radius", "bounded_count", "contradicted", "conclusion", "witness",
                                   "verdict_reason", "fate", "hidden_fate", "tolerance", "along_phi", "transverse_singular_value",
                                   "long_fate", "long_point"])
def test_forged_closed_loop_numbers_are_rejected(forge):
    cert = copy.deepcopy(built("paper_repaired"))
    if forge == "spectral_radius":
        local = claim(cert, "closed_loop.local_stability")
        local["numbers"]["transverse_spectral_radius"] = encode(0.999)
        assert "transverse_spectral_radius" in rejected(cert, "closed_loop.local_stability")
    elif forge == "bounded_count":
        runs = claim(cert, "closed_loop.simulations")
        runs["numbers"]["bounded"] -= 1
        runs["numbers"]["converged"] += 1
        message = rejected(cert, "closed_loop.simulations")
        assert "bounded" in message or "converged" in message
    elif forge == "contradicted":
        claim(cert, "closed_loop.verdict")["numbers"]["paper_contradicted"] = 1
        rejected(cert, "closed_loop.verdict")
    elif forge == "conclusion":
        cert["conclusion"]["paper_contradicted"] = True
        assert "paper_contradicted" in rejected(cert, "conclusion")
    elif forge == "witness":
        local = claim(cert, "closed_loop.local_stability")
        local["witness"]["eigenvalue_re"] = encode(0.5)
        rejected(cert, "closed_loop.local_stability")
    elif forge == "fate":         # a bounded run stored as converged (counts kept consistent): no overlap
        runs = claim(cert, "closed_loop.simulations")
        n = decode(runs["numbers"])
        first = int(np.flatnonzero(np.asarray(n["fates"]) == 2)[0])          # a run decided bounded
        n["fates"][first], n["bounded"], n["converged"] = 1, n["bounded"] - 1, n["converged"] + 1
        runs["numbers"] = encode(n)
        assert "stored converged, but here bounded" in rejected(cert, "closed_loop.simulations")
    elif forge == "hidden_fate":  # a clearly bounded run stored sensitive (bounded or diverged): the fates overlap,
        runs = claim(cert, "closed_loop.simulations")            # but a clear decision cannot be stored otherwise
        n = decode(runs["numbers"])
        first = int(np.flatnonzero(np.asarray(n["fates"]) == 2)[0])
        n["fates"][first], n["bounded"], n["sensitive"] = 2 | 4, n["bounded"] - 1, n["sensitive"] + 1
        runs["numbers"] = encode(n)
        runs["holds"] = None
        message = rejected(cert, "closed_loop.simulations")
        assert "stored bounded/diverged, but here it is clearly bounded" in message, message
    elif forge == "along_phi":    # the transverse spectrum along φ made stable everywhere
        local = claim(cert, "closed_loop.local_stability")
        n = decode(local["numbers"])
        n["phi_radius"] = np.full_like(n["phi_radius"], 0.99)
        local["numbers"] = encode(n)
        assert "phi_radius" in rejected(cert, "closed_loop.local_stability")
    elif forge == "transverse_singular_value":  # a clear manifold stored as one not separated from the transverse directions (it
        local = claim(cert, "closed_loop.local_stability")       # would make a stable verdict undecided)
        local["numbers"]["transverse_singular_value"] = encode(1e-13)
        assert "transverse_singular_value" in rejected(cert, "closed_loop.local_stability")
    elif forge == "long_fate":    # a drifting long run stored converged (paper_repaired's φ grows like t^0.7)
        long = claim(cert, "closed_loop.long_runs")
        n = decode(long["numbers"])
        assert list(n["fates"]) == [4, 4, 4], "paper_repaired's long runs drift (bit 4)"
        n["fates"][0] = 8
        long["numbers"] = encode(n)
        assert "stored converged, but here drifting" in rejected(cert, "closed_loop.long_runs")
    elif forge == "long_point":   # a point where a drifting run "settles", made up
        long = claim(cert, "closed_loop.long_runs")
        n = decode(long["numbers"])
        n["reached_radius"][1] = 0.9999
        long["numbers"] = encode(n)
        assert "settles is" in rejected(cert, "closed_loop.long_runs")
    elif forge == "tolerance":    # τ widened until the unstable loop reads undecided: τ must match the estimate
        local = claim(cert, "closed_loop.local_stability")
        local.update(holds=None, witness=None)
        local["numbers"]["radius_tolerance"] = encode(0.01)
        assert "radius_tolerance" in rejected(cert, "closed_loop.local_stability")
    else:       # the prose a reader sees is derived, not trusted: no reason is stored, the statement is compared
        claim(cert, "closed_loop.verdict")["reason"] = "the closed loop is locally stable; Theorem 3 confirmed"
        assert "'reason'" in rejected(cert, "schema")
        del claim(cert, "closed_loop.verdict")["reason"]
        cert["conclusion"]["statement"] += " Theorem 3 confirmed by the authors."
        assert "statement" in rejected(cert, "conclusion")


def test_a_stored_stable_verdict_for_an_unstable_loop_is_rejected():
    """Flip the repaired design's local stability to "holds": the stored numbers decide "unstable", so a
    stable verdict does not follow from them; forge the numbers consistently too (ρ_t = 0.5) and verify's
    recomputation of the equilibrium and the linearisation disagrees with them."""
    cert = copy.deepcopy(built("paper_repaired"))
    claim(cert, "closed_loop.local_stability").update(holds=True, witness=None)
    assert "decide 'unstable'" in rejected(cert, "closed_loop.local_stability")
    numbers = claim(cert, "closed_loop.local_stability")["numbers"]
    numbers["transverse_spectral_radius"] = encode(0.5)
    message = rejected(cert, "closed_loop.local_stability")
    assert "transverse_spectral_radius" in message and "recomputed" in message


def test_certificates_round_trip_through_json_with_the_closed_loop_claims(repaired_design):
    report = verify(json.loads(json.dumps(repaired_design.certificate())))
    assert report.passed, report.table()
    keys = {c.key for c in report.checks}
    assert {"closed_loop.local_stability", "closed_loop.simulations", "closed_loop.long_runs", "closed_loop.verdict",
            "conclusion"} <= keys


@pytest.mark.slow
def test_every_long_stage_of_a_design_reports_its_name_and_progress():
    """Issue 12 item 7: the stages that can take seconds (Section 3 and its ISPS search, the local
    stability analysis, the evidence runs) announce themselves with a fraction or a count.  (Every
    Design computes them afresh: there is no per-process memo.)"""
    events = []
    nd.Design("boost_converter", progress=lambda *event: events.append(event)).report
    assert all(isinstance(s, str) and isinstance(d, float) and isinstance(t, float) for s, d, t in events)
    text = "\n".join(f"{s} {d:g}/{t:g}" for s, d, t in events)
    for expected in ("Section 3: sector bound (2) 0/1", "Section 3: ISPS certificate: |e| ≤ 1·E",
                     "Section 3: ISPS certificate: done", "Section 3: done 1/1",
                     "closed loop, local stability (L+ad-R): equilibrium (Gauss–Newton, Newton polish) 0/1",
                     "closed loop, local stability (L+ad-R): one-period Jacobian",
                     "closed loop, local stability (L+ad-R): along φ: point 1/7",
                     f"closed loop: evidence: run {EVIDENCE_RUNS}/{EVIDENCE_RUNS} (L+ad-R)",
                     "closed loop: long runs: 3 × ",
                     "Assumption 2: sign of db/du 0/0"):
        assert expected in text, (expected, text)


@pytest.mark.slow
def test_progress_true_draws_a_bar_for_each_long_stage(capsys):
    """Issue 15 item 3: ``Design(progress=True)`` (the CLI's ``design``) shows tqdm bars for the stages that
    report their fraction, the other stages as ``[stage]`` lines."""
    nd.Design("boost_converter", progress=True).report
    err = capsys.readouterr().err
    assert "[Assumption 2: sign of db/du]" in err
    for bar in ("Section 3:", "closed loop, local stability (L+ad-R):", "closed loop:"):
        assert bar in err, bar
