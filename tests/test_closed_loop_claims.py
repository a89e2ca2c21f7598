"""The toolbox's own claims on the closed loop (issue 12 items 4–5, issue 29): local stability of the sampled-data
loop, the runs from the certified region (corners, face centres, interior; classes by rate), and the verdict set
against Theorem 3, in designs and in certificates.

References: the eigenvalue's rate log|λ|/Td and the discrete/continuous correspondence by hand; an
independent long simulation (tighter tolerances) from the stored witness, its excursion measured by hand; the counts
of the evidence re-derived from the stored runs' classes; forged numbers, classes and conclusions rejected by verify.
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
from nmpnn_design.claims.theorem3 import certified_region
from nmpnn_design.closed_loop.long_run import LONG_RUN_CLASSES, evidence_guard, mask_classes
from nmpnn_design.closed_loop.options import SimulationOptions

BIT = {c: 1 << i for i, c in enumerate(LONG_RUN_CLASSES)}


def claim(cert, key):
    return next(c for c in cert["claims"] if c["key"] == key)


def rejected(cert, key):
    report = verify(cert)
    assert not report.passed and not report.internal_errors, report.table()
    check = next(c for c in report.checks if c.key == key)
    assert check.outcome == "wrong", report.table()
    return check.message


@pytest.mark.slow
def test_relative_degree_3_contradicts_theorem_3_with_a_witness():
    """The plant of the issue: every paper claim holds, yet the loop is locally unstable and a run's plant
    diverges — the certificate must say that Theorem 3 is contradicted, never "stable"."""
    d = design("relative_degree_3")
    report = d.report
    assert all(c.holds for c in report.claims if c.kind in ("hypothesis", "conclusion"))
    local = report["closed_loop.local_stability"]
    assert local.holds is False
    w = local.witness
    lam = complex(w["eigenvalue_re"], w["eigenvalue_im"])
    assert abs(lam) == pytest.approx(w["modulus"], rel=1e-12) and abs(lam) > 1
    assert w["rate"] == pytest.approx(math.log(abs(lam)) / d.spec.nn.Td, rel=1e-9)
    runs = report["closed_loop.long_runs"]
    labels = [mask_classes(int(m)) for m in runs.numbers["fates"]]
    assert runs.holds is False and ("diverged",) in labels and runs.numbers["n_runs"] == 1 + 1 + 16 + 8 + 4
    verdict = report["closed_loop.verdict"]
    assert verdict.holds is False and verdict.numbers["paper_contradicted"] == 1
    assert "CONTRADICTED" in verdict.reason
    cert = d.certificate()
    assert cert["conclusion"]["paper_contradicted"] is True and "CONTRADICTED" in cert["conclusion"]["statement"]
    # the witness run, re-run independently with tolerances 100x tighter: its plant leaves 100 times the certified
    # region (measured here by hand) at the stored time
    box = certified_region(d.spec)
    x0 = {name: runs.witness[name] for name in d.plant.state_names}
    tight = d.simulate("L+ad-R", x0=x0, t_final=runs.numbers["t_final"],
                       options=SimulationOptions(rtol=1e-10, atol=1e-12, bound=evidence_guard(box), wall_time=None))
    centre, half = (box.lower + box.upper) / 2, (box.upper - box.lower) / 2
    ratio = np.max(np.where(np.isfinite(tight.x), np.abs(tight.x - centre) / half, np.inf), axis=1)
    beyond = np.flatnonzero(ratio > 100.0)
    assert beyond.size and tight.t[beyond[0]] == pytest.approx(runs.witness["t_stop"], abs=0.5)


@pytest.mark.slow
def test_a_plant_where_everything_holds_gets_a_stable_verdict():
    report = design("boost_converter").report
    assert report.holds is True
    assert report["closed_loop.verdict"].numbers["paper_contradicted"] == 0
    assert report["closed_loop.local_stability"].numbers["transverse_spectral_radius"] < 1


def test_the_repaired_design_contradicts_theorem_3_from_a_corner_of_its_region(repaired_design):
    """Issue 29: every paper claim holds on paper_repaired, yet from the corner (z1, z2, η) = (−0.5, 2, 0.25) of its
    certified region the plant escapes in finite time (η, z2 grow past 100 half-widths of the box at 3.27 s) while
    |u| stays below 10 — no input spike.  Reference: scipy's LSODA on the same loop (its own delay-line bookkeeping)
    at rtol 1e-10.  The runs are the origin, x0, the 8 corners and 6 face centres of the (z1, z2, η) box and 4
    interior points; the stored classes are the runs'."""
    from nmpnn_design.closed_loop.reference import simulate_reference

    report = repaired_design.report
    runs = report["closed_loop.long_runs"]
    evidence = repaired_design.long_runs
    assert runs.numbers["n_runs"] == len(evidence.fates) == 1 + 1 + 8 + 6 + 4
    assert evidence.kinds.count("corner") == 8 and evidence.kinds.count("face centre") == 6
    assert [int(m) for m in runs.numbers["fates"]] == list(evidence.fates)
    assert "20 runs from the origin, x0, 8 corners, 6 face centres, 4 interior points" in runs.reason
    assert report["assumption1.sector"].numbers["c0"] > 0
    assert all(c.holds for c in report.claims if c.kind in ("hypothesis", "conclusion"))
    w = runs.witness
    corner = np.array([w["z1"], w["z2"], w["eta"]])
    assert evidence.kinds[int(w["run"]) - 1] == "corner" and np.array_equal(corner, [-0.5, 2.0, 0.25])
    assert w["t_stop"] == pytest.approx(3.27, abs=0.05)
    verdict = report["closed_loop.verdict"]
    assert verdict.holds is False and verdict.numbers["paper_contradicted"] == 1 and "CONTRADICTED" in verdict.reason
    ref = simulate_reference(repaired_design.simulator().closed_loop, corner, "L+ad-R", 3.2, rtol=1e-10, atol=1e-12)
    half = np.array([0.5, 2.0, 0.25])
    excursion = np.max(np.abs(ref["x"]) / half, axis=1)
    at = {t: excursion[np.searchsorted(ref["t"], t)] for t in (2.5, 3.0, 3.2)}
    assert 1.0 < at[2.5] < at[3.0] < at[3.2] and at[3.2] > 20.0         # leaving the box ever faster
    assert np.max(np.abs(ref["u"])) < 10.0                               # not an input spike


@pytest.mark.slow
def test_the_corner_divergence_of_v040s_tuned_two_internal_states_is_found_and_named():
    """Issue 29 item 4: v0.4.0's tuned two_internal_states (docs/cases/two_internal_states_corner_divergence.toml)
    passed its 12 seeded evidence runs; the issue's independent runs found corners of its certified box diverging.
    The corner evidence finds one: every paper claim holds, a run from a corner of the (z1, z2, η1, η2) box is the
    witness, its plant leaves 100 half-widths of the box, and Theorem 3 is contradicted.  Reference: scipy's LSODA
    from the witness corner (rtol 1e-10): the plant leaves the box ever faster with |u| far below an input spike."""
    from helpers import ROOT

    from nmpnn_design.closed_loop.long_run import INPUT_SPIKE
    from nmpnn_design.closed_loop.reference import simulate_reference

    case = nd.Design(nd.load_spec(ROOT / "docs" / "cases" / "two_internal_states_corner_divergence.toml"))
    report = case.report
    assert all(c.holds for c in report.claims if c.kind in ("hypothesis", "conclusion"))
    runs, evidence = report["closed_loop.long_runs"], case.long_runs
    assert runs.holds is False and runs.numbers["n_runs"] == 1 + 16 + 8 + 4          # x0 lies outside the box
    w = runs.witness
    assert evidence.kinds[int(w["run"]) - 1] == "corner"
    assert mask_classes(int(runs.numbers["fates"][int(w["run"]) - 1])) == ("diverged",)
    box = certified_region(case.spec)
    corner = np.array([w[name] for name in case.plant.state_names])
    assert np.all((corner == box.lower) | (corner == box.upper))
    verdict = report["closed_loop.verdict"]
    assert verdict.holds is False and verdict.numbers["paper_contradicted"] == 1 and "CONTRADICTED" in verdict.reason
    t_end = float(w["t_stop"]) - 0.2
    ref = simulate_reference(case.simulator().closed_loop, corner, "L+ad-R", t_end, rtol=1e-10, atol=1e-12)
    centre, half = (box.lower + box.upper) / 2, (box.upper - box.lower) / 2
    excursion = np.max(np.abs(ref["x"] - centre) / half, axis=1)
    at = [excursion[np.searchsorted(ref["t"], t) - 1] for t in (t_end - 1.0, t_end - 0.5, t_end)]
    assert 1.0 < at[0] < at[1] < at[2] and at[2] > 10.0                   # leaving the box ever faster
    assert np.max(np.abs(ref["u"])) < INPUT_SPIKE     # the plant is far out while |u| is below an input spike


def _first(n, fate):
    """The first run stored with exactly the classes ``fate`` (a bit mask)."""
    return int(np.flatnonzero(np.asarray(n["fates"]) == fate)[0])


@pytest.mark.parametrize("forge", ["spectral_radius", "events", "contradicted", "conclusion", "witness",
                                   "verdict_reason", "fate", "hidden_fate", "tolerance", "along_phi", "transverse_singular_value",
                                   "long_point", "excursion"])
def test_forged_closed_loop_numbers_are_rejected(forge):
    cert = copy.deepcopy(built("paper_repaired"))
    if forge == "spectral_radius":
        local = claim(cert, "closed_loop.local_stability")
        local["numbers"]["transverse_spectral_radius"] = encode(0.999)
        assert "transverse_spectral_radius" in rejected(cert, "closed_loop.local_stability")
    elif forge == "events":       # an input spike made up for a calm run (the events follow from the stored peak)
        runs = claim(cert, "closed_loop.long_runs")
        n = decode(runs["numbers"])
        calm = int(np.flatnonzero(np.asarray(n["events"]) == 0)[0])
        n["events"][calm] = 1
        runs["numbers"] = encode(n)
        assert "do not follow from its peak" in rejected(cert, "closed_loop.long_runs")
    elif forge == "contradicted":     # the contradiction (a corner's plant diverges) hidden
        verdict = claim(cert, "closed_loop.verdict")
        assert verdict["numbers"]["paper_contradicted"] == 1
        verdict["numbers"]["paper_contradicted"] = 0
        rejected(cert, "closed_loop.verdict")
    elif forge == "conclusion":
        assert cert["conclusion"]["paper_contradicted"] is True
        cert["conclusion"]["paper_contradicted"] = False
        assert "paper_contradicted" in rejected(cert, "conclusion")
    elif forge == "witness":
        local = claim(cert, "closed_loop.local_stability")
        local["witness"]["eigenvalue_re"] = encode(0.5)
        rejected(cert, "closed_loop.local_stability")
    elif forge == "fate":         # a drifting run stored converged (paper_repaired's φ grows like t^0.7): no overlap
        runs = claim(cert, "closed_loop.long_runs")
        n = decode(runs["numbers"])
        n["fates"][_first(n, BIT["drifting"])] = BIT["converged"]
        runs["numbers"] = encode(n)
        assert "stored converged, but here drifting" in rejected(cert, "closed_loop.long_runs")
    elif forge == "hidden_fate":  # a clearly drifting run stored "drifting or converged": the classes overlap, but a
        runs = claim(cert, "closed_loop.long_runs")         # clear decision cannot be stored otherwise
        n = decode(runs["numbers"])
        n["fates"][_first(n, BIT["drifting"])] = BIT["drifting"] | BIT["converged"]
        runs["numbers"] = encode(n)
        message = rejected(cert, "closed_loop.long_runs")
        assert "stored drifting/converged, but here it is clearly drifting" in message, message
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
    elif forge == "long_point":   # a point where a drifting run "settles", made up
        runs = claim(cert, "closed_loop.long_runs")
        n = decode(runs["numbers"])
        n["reached_radius"][_first(n, BIT["drifting"])] = 0.9999
        runs["numbers"] = encode(n)
        assert "settles is" in rejected(cert, "closed_loop.long_runs")
    elif forge == "excursion":    # a decided run that completed without events (a drifting one here): compared
        runs = claim(cert, "closed_loop.long_runs")
        n = decode(runs["numbers"])
        calm = [i for i, (m, e) in enumerate(zip(n["fates"], n["events"])) if int(m) == BIT["drifting"] and e == 0]
        n["excursion"][calm[-1]] *= 1.5
        runs["numbers"] = encode(n)
        assert "excursion" in rejected(cert, "closed_loop.long_runs")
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
    assert {"closed_loop.local_stability", "closed_loop.long_runs", "closed_loop.verdict", "conclusion"} <= keys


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
                     "closed loop: runs: 14 × 400 s (L+ad-R) 0/1", "closed loop: runs: 14 done (L+ad-R) 1/1",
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
