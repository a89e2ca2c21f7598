"""The design search (nmpnn_design.tuning): the family, the objective's order, feasibility as every
required claim holding, executors (in-process, process pool, Dask), interruption, the tuned spec and its
certificate, the CLI, and the committed tuned designs of every example."""

from __future__ import annotations

import copy
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from helpers import verified_here

import nmpnn_design as nd
from nmpnn_design.claims.certificate import load_certificate
from nmpnn_design.claims.registry import CERTIFYING_KINDS, REGISTRY
from nmpnn_design.claims.verify import verify_certificate
from nmpnn_design.cli import main
from nmpnn_design.closed_loop.basins import operating_ranges
from nmpnn_design.core.errors import InputError, SpecError
from nmpnn_design.core.jsonable import to_jsonable
from nmpnn_design.model.examples import EXAMPLES, load_example
from nmpnn_design.model.spec import load_spec, spec_to_toml
from nmpnn_design.tuning import (
    PARAMETERS,
    _base_unit,
    _fraction,
    _score,
    _Settings,
    apply_parameters,
    closed_loop_acceptance,
    evaluate_candidate,
    resting_on_the_paper_law,
    robust_choices,
    tunable_parameters,
    tune,
)

ROOT = Path(__file__).resolve().parents[1]
TUNED_CERTIFICATES = sorted((ROOT / "certificates" / "tuned").glob("*.json"))
#: A cheap search: r = 1, one internal state; 3 × 3 grids.
SMALL = dict(budget=6, population=5, points=3, final_points=3, progress=False)


def settings(**kw):
    base = dict(points=3, t_final=None, proof_boxes=None, threads=None, keep_steppers=False, search_kc=False)
    return _Settings(**(base | kw))


# -- the spec writer -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", EXAMPLES)
def test_spec_to_toml_reads_back_to_the_same_spec(name):
    raw = load_example(name).raw
    text = spec_to_toml(raw, header=("first line", "second"), comments={"nn.gamma_w": "a note", "sets.u": "x"})
    assert text.startswith("# first line\n# second\n")
    assert load_spec(text).raw == raw


def test_spec_to_toml_writes_numpy_numbers_as_numbers():
    raw = copy.deepcopy(load_example("paper").raw)
    raw["nn"]["gamma_w"], raw["nn"]["hidden"] = np.float64(0.25), np.int64(12)
    back = load_spec(spec_to_toml(raw)).raw["nn"]
    assert back["gamma_w"] == 0.25 and back["hidden"] == 12 and type(back["hidden"]) is int


def test_spec_to_toml_refuses_what_toml_cannot_hold():
    raw = copy.deepcopy(load_example("paper").raw)
    raw["nn"]["gamma_w"] = float("nan")
    with pytest.raises(SpecError, match="non-finite") as info:
        spec_to_toml(raw)
    assert info.value.parameter == "nn.gamma_w"


# -- the family -----------------------------------------------------------------------------------
def test_time_scaling_moves_every_pole_and_zero_and_keeps_the_dc_gain():
    raw = load_example("paper_repaired").raw
    out = apply_parameters(raw, {"L_speed": 2.0, "ad_speed": 0.5, "T_speed": 4.0})
    ed, new = raw["error_dynamics"], out["error_dynamics"]
    for num, den, a in (("N_L", "D_L", 2.0), ("N_ad", "D_ad", 0.5)):
        assert np.allclose(np.sort_complex(np.roots(new[den])), np.sort_complex(a * np.roots(ed[den])), rtol=1e-5)
        assert np.allclose(np.sort_complex(np.roots(new[num])), np.sort_complex(a * np.roots(ed[num])), rtol=1e-5)
        assert new[num][-1] / new[den][-1] == pytest.approx(ed[num][-1] / ed[den][-1], rel=1e-5)
        assert new[den][0] == ed[den][0]
    assert np.roots(new["T"]) == pytest.approx(4.0 * np.roots(ed["T"]), rel=1e-5)   # T = 0.5 s + 1: zero −2 → −8
    assert raw == load_example("paper_repaired").raw                                  # the base is not changed


def test_leak_factors_and_box_by_hand():
    raw = load_example("paper").raw                       # D_L = s (s + 7): the integrator gets the leak
    out = apply_parameters(raw, {"leak": 0.05, "N_L": 2.0, "gamma_phi": 0.1, "k": 3.0, "Q1": 2.0,
                                 "box_z1": 0.5, "box_eta": 0.25}, q1_reference=((1.0,),))
    assert out["error_dynamics"]["D_L"] == pytest.approx([1.0, 7.05, 0.35])
    assert out["error_dynamics"]["N_L"] == [36.0, 32.0, 24.0]
    assert out["nn"]["gamma_phi"] == pytest.approx(0.01)
    assert out["internal"]["k"] == [-4.5] and out["internal"]["Q1"] == [[2.0]]
    assert out["sets"]["z1"] == [-0.5, 0.5] and out["sets"]["eta"] == [-0.125, 0.125]
    assert out["sets"]["u"] == raw["sets"]["u"] and out["sets"]["z2"] == raw["sets"]["z2"]
    assert apply_parameters(raw, {"N_L": 1 / 3})["error_dynamics"]["N_L"] == [6.0, 5.33333, 4.0]  # 6 digits
    # Q1 is a factor on the spec's Q1, else on the Q1 the LMI chose for the spec (q1_reference); factor 1 on an
    # unspecified Q1 keeps the spec's own rule
    assert apply_parameters(raw, {"Q1": 3.0}, q1_reference=((0.5,),))["internal"]["Q1"] == [[1.5]]
    assert "Q1" not in apply_parameters(raw, {"Q1": 1.0})["internal"]
    with pytest.raises(InputError, match="q1_reference"):
        apply_parameters(raw, {"Q1": 3.0})
    with pytest.raises(InputError, match="no real root"):               # D_L with complex roots only
        apply_parameters(load_example("relative_degree_3").raw | {"error_dynamics": dict(
            load_example("relative_degree_3").raw["error_dynamics"], D_L=[1.0, 1.0, 1.0])}, {"leak": 0.1})


def test_the_robust_family_by_hand():
    """The law is chosen from the unit interval split evenly among (47), σ and e-modification (a projection spec keeps
    its own as a fourth); a new law starts from ROBUST_START, the constants of the others are removed; the constant
    and the dead zone are factors."""
    raw = load_example("paper").raw
    assert robust_choices(raw) == ("none", "sigma", "e-mod")
    sigma = apply_parameters(raw, {"robust_law": 0.5, "robust_constant": 3.0})["nn"]
    assert sigma["robust"] == "sigma" and sigma["sigma"] == 3.0 and "nu" not in sigma
    emod = apply_parameters(raw, {"robust_law": 0.9})["nn"]
    assert emod["robust"] == "e-mod" and emod["nu"] == 10.0 and "sigma" not in emod
    assert "robust" not in apply_parameters(raw, {"robust_law": 0.1})["nn"]          # (47) kept
    spec_sigma = copy.deepcopy(raw)
    spec_sigma["nn"] |= {"robust": "sigma", "sigma": 2.0, "dead_zone": 1e-3}
    back = apply_parameters(spec_sigma, {"robust_law": 0.0, "dead_zone": 4.0})["nn"]
    assert back["robust"] == "none" and "sigma" not in back and back["dead_zone"] == 0.004
    projection = copy.deepcopy(raw)
    projection["nn"] |= {"robust": "projection", "bound_w": 1.0, "bound_V": 2.0, "bound_phi": 3.0}
    assert robust_choices(projection) == ("none", "sigma", "e-mod", "projection")
    bounds = apply_parameters(projection, {"robust_law": 0.99, "robust_constant": 0.5})["nn"]
    assert (bounds["bound_w"], bounds["bound_V"], bounds["bound_phi"]) == (0.5, 1.0, 1.5)
    for values in ({"robust_law": 0.5}, {"robust_law": 0.9}, {"robust_law": 0.0}):
        load_spec(apply_parameters(spec_sigma, values))        # every written law is a valid spec
    # the spec's own law is the search's first point (the middle of its share of the interval)
    assert _base_unit("robust_law", spec_sigma, (0.0, 1.0)) == pytest.approx(0.5)
    # what a law beyond the paper cannot meet: (47) itself and the theorems resting on it (the registry's graph)
    assert resting_on_the_paper_law() == {"section43.adaptive_law", "theorem2.tracking", "theorem3.small_gain"}


def _claim(holds, fates=(), numbers=None):
    from types import SimpleNamespace

    word = {True: "holds", False: "fails", None: "undecided"}[holds]
    return SimpleNamespace(holds=holds, verdict_word=word, reason=f"stand-in {word}",
                           numbers={"fates": list(fates)} if numbers is None else numbers)


def test_the_closed_loop_acceptance_rule():
    """Issue 23 item 6: feasible only when the toolbox's verdict holds, or is undecided with no run that may have
    diverged, failed or drifted; a law beyond the paper needs it to hold."""
    from nmpnn_design.closed_loop.long_run import LONG_RUN_CLASSES

    def long(*classes):
        return sum(1 << LONG_RUN_CLASSES.index(c) for c in classes)

    def claims(verdict, runs=(long("converged"),)):
        return {"closed_loop.verdict": _claim(verdict), "closed_loop.long_runs": _claim(None, runs)}
    assert closed_loop_acceptance(claims(True), False) == (True, "")
    assert closed_loop_acceptance(claims(True), True) == (True, "")
    ok, why = closed_loop_acceptance(claims(False), False)
    assert not ok and why.startswith("closed_loop.verdict fails")
    # undecided on a threshold only (a run converged or bounded): documented, accepted for the paper's law
    assert closed_loop_acceptance(claims(None, runs=(long("converged"), long("converged", "bounded"))), False)[0]
    ok, why = closed_loop_acceptance(claims(None), True)
    assert not ok and "beyond the paper" in why
    ok, why = closed_loop_acceptance(claims(None, runs=(long("converged"), long("drifting", "converged"))), False)
    assert not ok and "run 2 may have drifting" in why
    ok, why = closed_loop_acceptance(claims(None, runs=(long("bounded", "diverged"),)), False)
    assert not ok and "run 1 may have diverged" in why
    ok, why = closed_loop_acceptance(claims(None, runs=(long("failed"),)), False)
    assert not ok and "failed" in why


@pytest.mark.slow
def test_a_diverging_corner_makes_a_candidate_infeasible_and_a_leakage_does_not_remove_it():
    """paper_repaired: every paper claim holds, yet the run from its corner (−0.5, 2, 0.25) diverges and the others
    drift (issue 29, docs/local-stability.md): infeasible, not swept, with the toolbox's reason.  The σ-modification
    (σ = 5, docs/robust-adaptation.md) removes the drift, not the corner's escape: beyond the paper ((47) and the
    theorems resting on it fail and are not required), and refused by the closed-loop claims too."""
    raw = load_example("paper_repaired").raw
    box = operating_ranges(load_example("paper_repaired"))
    r = tune("paper_repaired", parameters=[], points=3, final_points=3, workers=1, progress=False)
    assert r.stop == "nothing to search" and r.best is None and r.never_held == ("closed_loop.verdict",)
    drift = r.history[0]
    assert all(drift.verdicts[d.key] == "holds" for d in REGISTRY if d.kind in CERTIFYING_KINDS)
    assert drift.failing == ("closed_loop.verdict",) and not drift.feasible and drift.grid == 0
    assert drift.closed_loop["closed_loop.long_runs"] == "fails" and "run 6 diverged" in drift.reason
    assert 1.0 < drift.score < 2.0 and not drift.beyond_paper
    # the closest candidate met every paper claim: its basin on the spec's box is still measured (not certified)
    assert r.refused.raw == raw and r.refused.failing == ("closed_loop.verdict",) and r.refused.grid == 9
    assert "refused" in r.figures and r.to_dict()["refused"]["grid"] == 9 and not r.verified
    assert "closest, refused by the closed-loop claims" in r.summary()
    leak = evaluate_candidate(raw, {"robust_law": 0.5, "robust_constant": 5.0}, settings(box=box))
    assert leak.raw["nn"]["robust"] == "sigma" and leak.raw["nn"]["sigma"] == 5.0
    assert not leak.feasible and leak.beyond_paper and leak.grid == 0
    assert {k for k, w in leak.verdicts.items() if w != "holds"} <= resting_on_the_paper_law() | {"closed_loop.verdict"}
    assert leak.verdicts["section43.adaptive_law"] == "fails" and leak.closed_loop["closed_loop.local_stability"] == "holds"
    assert leak.closed_loop["closed_loop.long_runs"] == "fails" and "run 6 diverged" in leak.reason


def test_the_basin_is_swept_on_the_original_box_when_the_box_is_shrunk():
    """Issue 23 item 6: shrinking the box a candidate's claims are proved on never shrinks the box its basin is
    measured on; the area is the converged fraction of that box's area."""
    spec = load_example("van_de_vusse")
    box = operating_ranges(spec)
    cand, design, basins = evaluate_candidate(spec.raw, {"box_z1": 0.5, "box_eta": 0.5}, settings(box=box),
                                              with_design=True)
    assert cand.feasible, cand.reason
    assert design.spec.sets.z.range_of("z1") == pytest.approx(np.array(box["z1"]) * 0.5)
    z1 = basins.initial_conditions[:, basins.state_names.index("z1")]
    eta = basins.initial_conditions[:, basins.state_names.index(spec.sets.eta.names[0])]
    assert (z1.min(), z1.max()) == pytest.approx(box["z1"]) and (eta.min(), eta.max()) == pytest.approx(box["eta"])
    width = (box["z1"][1] - box["z1"][0]) * (box["eta"][1] - box["eta"][0])
    assert cand.area == pytest.approx(cand.converged / cand.grid * width) and cand.box_scale == 0.25


def test_the_q1_reference_is_the_q1_of_the_spec_design():
    """Without a spec Q1 the LMI (7) chooses Q1; for a given k, factor 1 on it gives the same P1 (the Lyapunov
    equation).  (With k = "lqr" the Q1 also chooses k: there the axis jumps at 1, docs/tune.md.)"""
    spec = load_example("paper_repaired")
    reference = nd.Design(spec).internal
    raw = apply_parameters(spec.raw, {"Q1": 1.0 + 1e-6}, q1_reference=tuple(map(tuple, reference.Q1.tolist())))
    again = nd.Design(load_spec(raw)).internal
    assert np.allclose(again.P1, reference.P1, rtol=1e-4) and again.k_c == pytest.approx(reference.k_c, rel=1e-3)


def test_the_parameters_that_apply_depend_on_the_spec():
    robust = {"robust_law", "robust_constant", "dead_zone"}
    every = set(PARAMETERS) - {"box_z1", "box_eta"} - robust
    assert set(tunable_parameters(load_example("paper"))) == every
    assert set(tunable_parameters(load_example("paper"), allow_box=True, robust=True)) == set(PARAMETERS) - {"dead_zone"}
    vdv = load_example("van_de_vusse")                     # k = "lqr", T = 1: no k factor, no T time scale
    assert set(tunable_parameters(vdv)) == every - {"k", "T_speed"}
    sigma = copy.deepcopy(load_example("paper").raw)
    sigma["nn"] |= {"robust": "sigma", "sigma": 2.0, "dead_zone": 1e-3}   # a robust spec: its constants are tuned
    assert set(tunable_parameters(sigma)) == every | {"robust_constant", "dead_zone"}
    for name in EXAMPLES:
        names = tunable_parameters(load_example(name))
        assert {"Q1", "k_c", "N_L", "gamma_w"} <= set(names)


def test_unknown_or_inapplicable_parameters_are_refused_before_any_work():
    with pytest.raises(InputError, match="unknown tunable") as info:
        tune("paper", parameters=["gamma_q"], **SMALL)
    assert info.value.parameter == "parameters"
    with pytest.raises(InputError, match="allow_box"):
        tune("paper", parameters=["box_z1"], **SMALL)
    with pytest.raises(InputError, match="changes nothing"):
        tune("van_de_vusse", parameters=["T_speed"], **SMALL)
    with pytest.raises(InputError, match="lower > 0"):
        tune("paper", parameters={"gamma_w": (0.0, 2.0)}, **SMALL)
    with pytest.raises(InputError, match="only shrunk"):
        tune("paper", parameters={"box_z1": (0.5, 2.0)}, allow_box=True, **SMALL)


# -- the objective -----------------------------------------------------------------------------
def test_the_best_is_chosen_lexicographically_and_the_scalar_keeps_the_first_tier():
    from nmpnn_design.tuning import Candidate

    def cand(converged, margin, tol, box=1.0):
        return Candidate(values={}, raw={}, feasible=True, score=_score(converged, 64, margin, tol, box),
                         converged=converged, grid=64, box_scale=box, spr_margin=margin, tolerable_error=tol)
    G = 64
    # the scalar of differential evolution: one more converging point beats everything below it, at any G
    for grid in (4, 64, 400):
        assert _score(10, grid, 1e-9, 1e-9, 0.01) < _score(9, grid, 1e9, 1e9, 1.0)
        assert -_score(0, grid, 1e9, 1e9, 1.0) < 1 / grid
    # the best: basin, then box, then margin (however small the difference), then tolerable |e|
    assert cand(10, 0.2001, 0.0).rank > cand(10, 0.2, 1e9).rank
    assert cand(10, 0.1, 0.0, box=0.9).rank > cand(10, 1e9, 1e9, box=0.8).rank
    assert cand(10, 0.2, 0.3).rank > cand(10, 0.2, 0.1).rank
    assert cand(11, 0.0, 0.0).rank > cand(10, 1e9, 1e9).rank
    # a feasible score is at most 0, an infeasible one 1 + the share of failing claims, an unbuilt one 2
    assert max(_score(c, G, m, t) for c in (0, 64) for m in (0, 1e9) for t in (0, 1e9)) <= 0.0


def test_a_candidate_failing_a_claim_is_infeasible_and_not_swept():
    cand = evaluate_candidate(load_example("paper").raw, {}, settings())
    cert = load_certificate(ROOT / "certificates" / "paper.json")
    stored = {c["key"]: c["holds"] for c in cert["claims"]}
    required = [d.key for d in REGISTRY if d.kind in CERTIFYING_KINDS]
    assert set(cand.verdicts) == set(required)
    assert set(cand.failing) == {k for k in required if stored[k] is not True}
    assert not cand.feasible and cand.grid == 0 and 1.0 < cand.score <= 2.0
    assert cand.score == pytest.approx(1.0 + len(cand.failing) / (len(required) + 1))
    assert cand.closed_loop == {}                 # a failing paper claim ends the evaluation before the closed loop


def test_a_spec_error_of_a_candidate_is_infeasible_with_its_reason():
    raw = copy.deepcopy(load_example("paper_repaired").raw)
    raw["nn"]["n1"] = 1                                       # n1 < r + 1
    cand = evaluate_candidate(raw, {}, settings())
    assert not cand.feasible and cand.score == 2.0 and "nn.n1" in cand.error


# -- the search --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_tune():
    return tune("van_de_vusse", workers=1, **SMALL)


def test_tune_finds_a_certified_design_and_writes_it(small_tune, tmp_path):
    r = small_tune
    assert r.evaluations == 6 and r.stop == "budget" and len(r.best_so_far) == 6
    assert r.best is not None and r.best.feasible and not r.best.failing
    required = [d.key for d in REGISTRY if d.kind in CERTIFYING_KINDS]
    assert all(r.best.verdicts[k] == "holds" for k in required)
    # the toolbox's closed-loop claims were computed and accepted: van_de_vusse's verdict is undecided only because a
    # long run settles within the band of rho_t = 1 (no drift, no divergence)
    assert set(r.best.closed_loop) == {d.key for d in REGISTRY if d.kind not in CERTIFYING_KINDS}
    assert r.best.verdicts["closed_loop.verdict"] == r.best.closed_loop["closed_loop.verdict"] != "fails"
    search_best = min((c for c in r.history if c.feasible), key=lambda c: c.score)
    assert r.best.raw == search_best.raw and r.best.converged == search_best.converged   # same 3 x 3 grid
    assert search_best.rank == max(c.rank for c in r.history if c.feasible)
    base = r.history[0].values                                 # the spec's own choices come first
    assert all(v == pytest.approx(1.0) for n, v in base.items() if n != "leak")
    path = r.write_spec(tmp_path / "tuned.toml")
    text = path.read_text()
    assert text.startswith("# van_de_vusse_tuned: written by `nmpnn-design tune`")
    tuned = load_spec(path)
    assert tuned.raw == r.tuned_raw and tuned.name == "van_de_vusse_tuned"
    for where, old, new in r.changes():
        section, key = where.split(".")
        assert tuned.raw[section][key] == new and f"tuned, was {old}" in text
    # the certificate is the tuned spec's, and verifies on its own
    assert r.certificate["spec"]["name"] == "van_de_vusse_tuned"
    assert verify_certificate(json.loads(json.dumps(r.certificate))).passed
    # a certificate with a required claim not holding is not "certified", even though it re-verifies
    broken = copy.deepcopy(r.certificate)
    next(c for c in broken["claims"] if c["key"] == "theorem1.isps")["holds"] = None
    from dataclasses import replace
    assert not replace(r, certificate=broken).certified
    fig = r.plot(tmp_path / "t.png")
    assert (tmp_path / "t.png").stat().st_size > 10_000 and len(fig.axes) == 2 + 8


def test_best_so_far_never_decreases_and_tracks_the_feasible_history(small_tune):
    best, seen = small_tune.best_so_far, []
    for cand, value in zip(small_tune.history, best):
        if cand.feasible:
            seen.append(cand)
        if seen:
            top = min(seen, key=lambda c: c.score)
            assert value == top.fraction
        else:
            assert np.isnan(value)
    finite = [b for b in best if not np.isnan(b)]
    assert finite == sorted(finite)


@pytest.mark.slow
def test_process_pool_and_dask_evaluate_the_same_search(small_tune):
    distributed = pytest.importorskip("distributed")
    kw = SMALL | dict(finish=False)
    with ProcessPoolExecutor(max_workers=2) as pool:
        on_pool = tune("van_de_vusse", executor=pool, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) \
            as cluster, distributed.Client(cluster) as client:
        on_dask = tune("van_de_vusse", executor=client.get_executor(), **kw)
    search = small_tune.history
    for other in (on_pool.history, on_dask.history):
        assert [c.values for c in other] == [c.values for c in search]
        assert [c.converged for c in other] == [c.converged for c in search]
        assert [c.verdicts for c in other] == [c.verdicts for c in search]


def test_interrupting_keeps_the_best_design_found():
    calls = []

    def progress(stage, done, total):
        calls.append((stage, done, total))
        if done == 3:
            raise KeyboardInterrupt
    r = tune("van_de_vusse", workers=1, finish=False, **(SMALL | dict(progress=progress)))
    assert r.stop == "interrupted" and r.evaluations == 3
    assert calls[-1][1:] == (3, SMALL["budget"]) and r.best is not None
    assert calls[-1][0] == f"tune: best feasible {_fraction(r.best)}"


def test_the_time_stops_the_search_within_a_generation_and_the_best_is_still_finished():
    """Issue 26 item 2: once ``time`` is spent no evaluation starts (in this process: after the first), the
    search stops with "time limit", and the best candidate so far is finished (certificate, verification)."""
    r = tune("van_de_vusse", workers=1, time=1e-3, **SMALL)
    assert r.stop == "time limit" and r.evaluations == 1          # the spec's own point, then the time is up
    assert r.best is not None and r.certified and r.tuned_toml().startswith("#")
    with pytest.raises(InputError, match="time"):
        tune("van_de_vusse", workers=1, time=-1.0, **SMALL)


def test_no_feasible_candidate_names_the_claim_none_could_meet():
    """∂b/∂u changes sign on the box, whatever the gains: Assumption 2 fails in every candidate."""
    r = tune("input_sign_changes", workers=1, **(SMALL | dict(budget=10)))     # two generations
    assert r.best is None and r.tuned_raw is None and not r.certified
    assert "assumption2.input_sign" in r.never_held_hypotheses
    assert set(r.never_held_hypotheses) <= {d.key for d in REGISTRY if d.kind == "hypothesis"}
    built = r.evaluations - r.unbuilt                      # a candidate may fail to build; none is counted twice
    assert r.evaluations == 10 and built == sum(c.built for c in r.history) > 0
    assert r.infeasibility["assumption2.input_sign"] == built
    shown = r.plot()                                               # the basin of the spec as given is still shown,
    # alone: one column (the tuned law's basin, Fig. 2's four panels), no blank half (issue 28)
    assert "before" in r.figures and len(shown.axes) == 1 + 4
    assert shown.notes == ("after: no feasible design was found",)
    assert shown.figure.get_figwidth() < 8 and "no feasible design" in shown.figure.get_suptitle()
    assert "no candidate meets the hypothesis: assumption2.input_sign" in r.summary()
    assert "--allow-box" in r.summary()
    with pytest.raises(InputError, match="nothing to write"):
        r.tuned_toml()


def test_an_infeasible_search_says_how_close_it_came_and_writes_the_closest_candidate(tmp_path):
    """Issue 26 item 3: on the paper's box no candidate meets (23) (b̂ = u, ∂b/∂u = 1 + z1²·exp(−z1²u) by hand);
    the result reports, per failing claim, the largest margin among the candidates it failed in — for (23) the
    margin 1 − |1 − ∂b/∂u / ∂b̂/∂u| at the stored counterexample, recomputed here from the hand formula — and
    writes the closest candidate as a spec marked NOT CERTIFIED, which loads."""
    import tomllib

    r = tune("paper", workers=1, finish=False, **(SMALL | dict(budget=6)))
    assert r.best is None and r.best_infeasible is not None
    rows = {row["claim"]: row for row in r.closest()}
    contraction = rows["assumption3.contraction"]
    assert contraction["failed_in"] == r.evaluations - r.unbuilt and contraction["best_margin"] < 0
    top = max((c for c in r.history if "assumption3.contraction" in c.margins),
              key=lambda c: c.margins["assumption3.contraction"][1])
    design = nd.Design(load_spec(top.raw))
    witness = design.contraction.witness
    z1, u = witness["z1"], witness["u"]
    by_hand = 1 - abs(1 - (1 + z1 ** 2 * np.exp(-z1 ** 2 * u)) / 1.0)
    assert contraction["best_margin"] == pytest.approx(by_hand, rel=1e-9)
    text = r.infeasible_toml()
    assert "NOT CERTIFIED" in text.splitlines()[0] and "assumption3.contraction" in text
    spec = load_spec(tomllib.loads(text))
    assert spec.name == "paper_infeasible" and spec.description.startswith("NOT CERTIFIED")
    assert "how close the search came" in r.summary() and r.to_dict()["closest"][0]["claim"] in rows
    written = r.write_infeasible_spec(tmp_path / "t.infeasible.toml")
    assert written.read_text(encoding="utf-8") == text


def test_the_factor_that_moves_a_margin_most_is_the_one_its_ranks_follow():
    """Spearman's ρ of each searched factor against a claim's margin: the margin rises with a (ρ = +1), b is noise,
    c is constant (no variation: never chosen)."""
    from nmpnn_design.tuning import Candidate, _strongest_factor

    rng = np.random.default_rng(0)
    cands = [Candidate(values={"a": a, "b": float(rng.uniform()), "c": 1.0}, raw={}, feasible=False, score=1.0,
                       margins={"section42.spr": ("m", a ** 3 - 1.0)}) for a in np.linspace(0.5, 2.0, 7)]
    found = _strongest_factor(cands, "section42.spr", ("a", "b", "c"))
    assert found == {"factor": "a", "rho": pytest.approx(1.0)}
    assert _strongest_factor(cands[:2], "section42.spr", ("a",)) == {"factor": None, "rho": None}


def test_candidates_that_cannot_be_built_are_counted_apart():
    raw = copy.deepcopy(load_example("van_de_vusse").raw)
    raw["error_dynamics"]["D_ad"] = [1.0, -30.0, 200.0]          # unstable D_ad: every candidate is refused
    r = tune(load_spec(raw), workers=1, finish=False, parameters=["gamma_w", "gamma_v"], **(SMALL | dict(budget=5)))
    assert r.best is None and r.unbuilt + sum(c.built for c in r.history) == r.evaluations
    r.summary(), r.to_dict()                                       # no KeyError on unbuilt candidates


def test_bad_arguments_are_refused_before_any_work():
    for kw, parameter in ((dict(proof_boxes=0), "proof_boxes"), (dict(workers=-3), "workers"),
                          (dict(population=3), "population"), (dict(executor="pool"), "executor")):
        with pytest.raises(InputError) as info:
            tune("van_de_vusse", **(SMALL | kw))
        assert info.value.parameter == parameter


def test_a_user_q1_is_verified():
    """Regression: a spec giving Q1 (as tune writes it) failed its own verification (list.tobytes)."""
    raw = copy.deepcopy(load_example("van_de_vusse").raw)
    raw["internal"]["Q1"] = [[2.0]]
    d = nd.Design(load_spec(raw))
    report = verify_certificate(json.loads(json.dumps(d.certificate())))
    assert report.passed, report.table()


# -- the CLI -----------------------------------------------------------------------------------
def test_cli_tune_writes_spec_certificate_figure_and_record(tmp_path, capsys):
    out = tmp_path / "sub" / "vdv.toml"
    code = main(["tune", "van_de_vusse", "-o", str(out), "--budget", "5", "--population", "5", "--points", "3",
                 "--final-points", "3", "--workers", "1", "--quiet"])
    stdout = capsys.readouterr().out
    assert code == 0, stdout
    for name in ("vdv.toml", "vdv.json", "vdv.png", "vdv.tune.json"):
        assert (tmp_path / "sub" / name).exists(), name
    record = json.loads((tmp_path / "sub" / "vdv.tune.json").read_text())
    assert record["evaluations"] == 5 and record["certified"] is True
    assert main(["verify", str(tmp_path / "sub" / "vdv.json")]) == 0
    assert "tune van_de_vusse: 5 evaluations" in stdout


def test_cli_default_outputs_sit_beside_the_tuned_spec():
    from nmpnn_design.cli.commands.tune import sibling

    assert sibling(Path("d/paper.tuned.toml"), ".json") == Path("d/paper.tuned.json")
    assert sibling(Path("d/t.json"), ".json") == Path("d/t.json.json")
    assert sibling(Path("t.toml"), ".tune.json") == Path("t.tune.json")


@pytest.mark.parametrize("argv, parameter", [
    (["--parameters", "gamma_q"], "--parameters"),
    (["--range", "gamma_w=0:2"], "--range"),
    (["--range", "gamma_w"], "--range"),
    (["--range", "gamma_w=2:1"], "--range"),
    (["--range", "box_z1=0.5:2", "--allow-box"], "--range"),
    (["--population", "3"], "--population"),
    (["--dask", "foo"], "--dask"),
    (["--certificate", "SAME"], "--output"),
    (["--budget", "0"], "--budget"),
    (["--points", "1"], "--points"),
])
def test_cli_tune_bad_options_exit_2_with_one_line(argv, parameter, tmp_path, capsys):
    same = "SAME" in argv
    out = tmp_path / ("t.toml" if same else "sub/t.toml")
    argv = [str(out) if a == "SAME" else a for a in argv]
    code = main(["tune", "paper", "-o", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2 and parameter in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not (tmp_path / "sub").exists()


def test_cli_tune_box_range_without_allow_box_is_bad_input(tmp_path, capsys):
    code = main(["tune", "paper", "-o", str(tmp_path / "t.toml"), "--range", "box_z1=0.3:1"])
    assert code == 2 and "box_z1" in capsys.readouterr().err


# -- the committed tuned designs ------------------------------------------------------------------
def test_every_example_has_a_tune_record():
    for name in EXAMPLES:
        rec = json.loads((ROOT / "docs" / "tuned" / f"{name}.tune.json").read_text())
        tuned = ROOT / "docs" / "tuned" / f"{name}.toml"
        if rec["best"] is None:
            assert rec["never_held"] or rec["infeasibility"], name
            assert not tuned.exists()
        else:
            assert rec["certified"] and tuned.exists()
            assert (ROOT / "certificates" / "tuned" / f"{name}.json").exists()


@pytest.mark.slow
@pytest.mark.parametrize("path", TUNED_CERTIFICATES, ids=lambda p: p.stem)
def test_committed_tuned_certificate_verifies_and_is_the_tuned_spec(path):
    cert = load_certificate(path)
    assert verified_here(path)["passed"]          # (the same verification as tests/test_portability.py's)
    tuned = load_spec(ROOT / "docs" / "tuned" / f"{path.stem}.toml")
    assert cert["spec"] == json.loads(json.dumps(to_jsonable(tuned.raw)))           # the certificate is the TOML's
    required = [d.key for d in REGISTRY if d.kind in CERTIFYING_KINDS]
    assert all(c["holds"] is True for c in cert["claims"] if c["key"] in required)


def test_nd_tune_is_the_function_also_after_importing_its_module():
    import nmpnn_design.tuning  # noqa: F401  (a submodule named like the function would shadow it)

    assert callable(nd.tune) and nd.tune is nmpnn_design.tuning.tune and nd.TuneResult.__name__ == "TuneResult"


@pytest.mark.slow
def test_interrupting_a_pool_search_keeps_what_finished_and_still_finishes():
    def progress(stage, done, total):
        if done == 3:
            raise KeyboardInterrupt
    with ProcessPoolExecutor(max_workers=2) as pool:
        r = tune("van_de_vusse", executor=pool, **(SMALL | dict(progress=progress)))
    assert r.stop == "interrupted" and r.evaluations == 3
    assert r.finish_error is None and r.certified and "after" in r.figures


@pytest.mark.slow
def test_ctrl_c_on_the_cli_keeps_the_best_design(tmp_path):
    """A real SIGINT to the process group (the worker processes get it too), as Ctrl-C in a terminal."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "t.toml"
    cmd = [sys.executable, "-m", "nmpnn_design", "tune", "van_de_vusse", "-o", str(out), "--budget", "60",
           "--points", "3", "--final-points", "3"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    err = ""
    while time.time() < deadline and "4/60" not in err:     # the bar has counted 4 evaluations
        err += os.read(proc.stderr.fileno(), 4096).decode(errors="replace")
    os.killpg(proc.pid, signal.SIGINT)
    stdout, rest = proc.communicate(timeout=300)
    assert proc.returncode == 0, rest[-2000:]
    assert "stopped: interrupted" in stdout and out.exists() and (tmp_path / "t.json").exists()
    assert main(["verify", str(tmp_path / "t.json")]) == 0


def test_the_cli_writes_the_closest_infeasible_candidate_beside_the_tuned_specs_name(tmp_path, capsys):
    from nmpnn_design import cli

    out = tmp_path / "t.toml"
    assert cli.main(["tune", "paper", "-o", str(out), "--budget", "6", "--population", "5", "--points", "3",
                     "--final-points", "3", "--workers", "1", "--quiet"]) == 0
    printed = capsys.readouterr()
    assert not out.exists() and (tmp_path / "t.infeasible.toml").exists()
    assert "NOT CERTIFIED" in printed.out and "how close the search came" in printed.out
    assert "nothing written to" in printed.err


def test_the_margins_signs_follow_each_claims_inequality():
    """Review findings: (13)'s margin is the signed distance of k_c into its feasible intervals (both ends: a k_c
    above the upper end is negative); an ISPS claim that fails with the origin stable and y_d in the box has no
    scalar margin (not E_inner > 0); (23)'s margin when it holds is 1 − its proved contraction bound."""
    from types import SimpleNamespace

    from nmpnn_design.tuning import CLAIM_MARGINS

    choice = SimpleNamespace(tolerable_error=None, feasible_intervals=[(-3.26, 159255.0)], k_c=2e5)
    assert CLAIM_MARGINS["theorem1.kc"](None, choice)[1] == pytest.approx(159255.0 - 2e5)
    inside = SimpleNamespace(tolerable_error=None, feasible_intervals=[(-3.26, 159255.0)], k_c=0.74)
    assert CLAIM_MARGINS["theorem1.kc"](None, inside)[1] == pytest.approx(4.0)
    vacuous = SimpleNamespace(holds=False, numbers={"linearization_eigenvalues": np.array([-0.7 + 0j]),
                                                    "e_inner": 0.23, "tolerable_error": 0.1})
    assert CLAIM_MARGINS["theorem1.isps"](vacuous, None) == (None, None)
    unstable = SimpleNamespace(holds=False, numbers={"linearization_eigenvalues": np.array([3.74 + 0j])})
    assert CLAIM_MARGINS["theorem1.isps"](unstable, None)[1] == pytest.approx(-3.74)
    proved = SimpleNamespace(holds=True, numbers={"contraction_bound": 0.8726, "ratio_margin": 1.402})
    label, value = CLAIM_MARGINS["assumption3.contraction"](proved, None)
    assert value == pytest.approx(1 - 0.8726) and "proved bound" in label


def test_tied_margins_share_their_rank_as_in_scipy():
    from scipy.stats import spearmanr

    from nmpnn_design.tuning import Candidate, _strongest_factor

    margins = [-0.4] * 5 + [-0.1]
    cands = [Candidate(values={"a": float(a)}, raw={}, feasible=False, score=1.0,
                       margins={"section42.spr": ("m", m)}) for a, m in zip(range(1, 7), margins)]
    rho = _strongest_factor(cands, "section42.spr", ("a",))["rho"]
    assert rho == pytest.approx(spearmanr(range(1, 7), margins).statistic) and rho < 0.7
