"""Long-horizon classes by rate (issue 23 item 4, closed_loop.long_run): hand-made runs whose rates are known in
closed form — e^{-0.5 t}, (1 + t)^{-0.7}, a sustained oscillation, an error that decays while φ grows like
t^{0.64} (the paper_repaired drift the issue measured), a settling parameter, a stopped run."""

import numpy as np
import pytest

from nmpnn_design.closed_loop.long_run import LONG_RUN_CLASSES, long_run_behaviour
from nmpnn_design.closed_loop.result import SimulationResult
from nmpnn_design.core.errors import InputError
from nmpnn_design.core.sets import Box

T = np.linspace(0.0, 400.0, 40001)


def run(e, status="ok", u=None, bound=1e4, **signals):
    t_stop = T[-1] if status == "ok" else 50.0
    keep = T <= t_stop
    return SimulationResult(t=T[keep], x=np.column_stack([e[keep], np.zeros(keep.sum())]), state_names=("z1", "eta"),
                            u=np.zeros(keep.sum()) if u is None else u[keep],
                            signals={"e": e[keep], **{k: v[keep] for k, v in signals.items()}},
                            status=status, reason="" if status == "ok" else "state exceeds the bound", t_stop=t_stop,
                            t_final=T[-1], mode="delayed", law="L+ad-R", law_vector=(1.0, 1.0), Td=0.01,
                            x0=np.zeros(2), options={"bound": bound})


def test_an_exponential_decay_is_converged_with_its_rate():
    out = long_run_behaviour(run(0.3 * np.exp(-0.05 * T) * np.cos(2 * T), phi=1.0 - np.exp(-T)))
    assert out.label == "converged" and out.rate == pytest.approx(0.05, rel=0.05)
    assert out.drift["phi"]["settled"]


def test_an_algebraic_decay_is_slowly_converging_with_its_exponent():
    out = long_run_behaviour(run(0.3 * (1.0 + T) ** -0.7))
    assert out.label == "slowly converging" and out.exponent == pytest.approx(-0.7, abs=0.03)
    assert out.fit_r2["algebraic"] > out.fit_r2["exponential"]


def test_a_sustained_oscillation_is_bounded():
    out = long_run_behaviour(run(0.2 * np.sin(0.7 * T)))
    assert out.label == "bounded" and abs(out.rate) < 1e-3


def test_a_parameter_growing_like_a_power_law_is_drift_even_while_the_error_decays():
    out = long_run_behaviour(run(0.3 * (1.0 + T) ** -0.71, phi=0.1 * (1.0 + T) ** 0.64, norm_w=1 - np.exp(-T / 5)))
    assert out.label == "drifting" and "phi keeps moving" in out.reason and "norm_w" not in out.reason
    assert out.drift["phi"]["ratio"] == pytest.approx((1 - 0.75 ** 0.64) / (0.75 ** 0.64 - 0.5 ** 0.64), rel=0.02)
    assert out.drift["phi"]["exponent"] == pytest.approx(0.64, abs=0.05)
    assert out.drift["norm_w"]["settled"]


def test_a_stopped_run_is_diverged_or_failed_and_bad_arguments_are_refused():
    # stopped with the plant beyond the simulator's bound (e^5 = 148 > 100): diverged, at the stop
    out = long_run_behaviour(run(np.exp(0.1 * T), status="diverged", bound=100.0))
    assert out.label == "diverged" and out.t_diverged == 50.0
    assert long_run_behaviour(run(np.exp(-T), status="solver_error")).label == "failed"     # never "bounded"
    short = SimulationResult(**{**vars(run(np.exp(-T))), "t": T[:10], "x": np.zeros((10, 2)), "u": np.zeros(10),
                                "signals": {"e": np.zeros(10)}})
    with pytest.raises(InputError, match="result"):
        long_run_behaviour(short)
    assert LONG_RUN_CLASSES[0] == "diverged"
    with pytest.raises(InputError, match="tail_fraction"):
        long_run_behaviour(run(np.exp(-T)), tail_fraction=0)
    with pytest.raises(InputError, match="result"):
        long_run_behaviour("a run")


BOX = Box(("z1", "eta"), [-0.5, -0.2], [0.5, 0.2])


def test_diverged_is_the_plant_leaving_a_hundred_times_its_box_never_an_input_spike():
    """Issue 29 item 2: "diverged" is the plant state beyond DIVERGENCE_FACTOR = 100 half-widths of the box (about
    its centre) or non-finite; |u| beyond INPUT_SPIKE and a stop at the numeric guard on u or the controller are
    events, reported with their peaks."""
    from nmpnn_design.closed_loop.long_run import (
        DIVERGENCE_FACTOR,
        INPUT_SPIKE,
        excursion,
        long_run_fates,
        mask_classes,
        plant_diverged,
    )

    assert DIVERGENCE_FACTOR == 100.0 and INPUT_SPIKE == 1e4
    # z1 = 0.5·e^{t/10} leaves 100 × 0.5 = 50 when e^{t/10} = 100: t = 10 ln 100 = 46.05 s (first sample after it)
    grows = run(0.5 * np.exp(T / 10.0), status="diverged", bound=1e6)
    out = long_run_behaviour(grows, region=BOX)
    assert out.label == "diverged" and out.t_diverged == pytest.approx(10 * np.log(100.0), abs=0.011)
    assert out.excursion == pytest.approx(np.exp(5.0), rel=1e-9)          # 0.5·e^5 / 0.5 at the stop, t = 50
    # a swing to 60 half-widths that comes back, with |u| up to 3e5: converged with an input spike, not diverged
    swing = 0.3 * np.exp(-0.05 * T) + 30.0 * np.exp(-((T - 5.0) ** 2))
    spiky = run(swing, u=3e5 * np.exp(-((T - 5.0) ** 2)))
    out = long_run_behaviour(spiky, region=BOX)
    assert out.label == "converged" and out.events == ("input spike",) and out.peak_u == pytest.approx(3e5, rel=1e-6)
    assert out.excursion == pytest.approx(excursion(spiky, BOX)) and 60.0 < out.excursion < 61.0
    assert mask_classes(long_run_fates(spiky, region=BOX)) == ("diverged", "converged")   # 60 is within 50–200
    calm = run(0.3 * np.exp(-0.05 * T) + 10.0 * np.exp(-((T - 5.0) ** 2)))
    assert mask_classes(long_run_fates(calm, region=BOX)) == ("converged",)              # 20 half-widths: decided
    # stopped at the guard by |u| (or the controller) with the plant at 3 half-widths: failed, never diverged
    guard = run(1.5 * np.ones_like(T), status="diverged", u=np.where(T < 49.9, 1.0, 2e6), bound=1e6)
    out = long_run_behaviour(guard, region=BOX)
    assert out.label == "failed" and out.events == ("input spike", "controller bound") and out.peak_u == 2e6
    assert not plant_diverged(guard, BOX) and not plant_diverged(guard)
    assert mask_classes(long_run_fates(guard, region=BOX)) == ("failed",)
    # without a box only a stop on the plant state is a divergence: the same growth stopped at a bound of 50 (the plant
    # beyond it) or of 1e6 (the plant at 74: the stop was not the plant's)
    assert long_run_behaviour(run(0.5 * np.exp(T / 10.0), status="diverged", bound=50.0)).label == "diverged"
    assert long_run_behaviour(grows).label == "failed" and long_run_behaviour(spiky).label == "converged"
    # a non-finite plant diverged
    nan = run(np.where(T < 20.0, 0.1, np.nan), status="diverged", bound=1e6)
    assert long_run_behaviour(nan, region=BOX).label == "diverged"


def test_evidence_points_are_the_origin_x0_every_corner_face_centre_and_seeded_interior_points():
    """Issue 29 item 1, against a hand enumeration: 1 + 1 + 2^n + 2n + 4 points for n = 3, each of its kind."""
    import itertools

    from nmpnn_design.closed_loop.long_run import EVIDENCE_INTERIOR, evidence_points, points_text

    box = Box(("z1", "z2", "eta"), [-0.5, -2.0, -0.25], [0.5, 2.0, 0.25])
    points, kinds = evidence_points(box, x0=[0.2, 0.0, 0.1], seed=0)
    assert EVIDENCE_INTERIOR == 4 and len(points) == len(kinds) == 1 + 1 + 8 + 6 + 4
    assert np.array_equal(points[0], np.zeros(3)) and np.array_equal(points[1], [0.2, 0.0, 0.1])
    corners = {tuple(c) for c in itertools.product((-0.5, 0.5), (-2.0, 2.0), (-0.25, 0.25))}
    assert {tuple(p) for p, k in zip(points, kinds) if k == "corner"} == corners
    faces = {tuple(p) for p, k in zip(points, kinds) if k == "face centre"}
    assert faces == {(-0.5, 0, 0), (0.5, 0, 0), (0, -2.0, 0), (0, 2.0, 0), (0, 0, -0.25), (0, 0, 0.25)}
    inside = points[np.array(kinds) == "interior"]
    assert bool(np.all(box.contains(inside))) and np.array_equal(inside, box.sample(4, 0))
    assert points_text(kinds) == "the origin, x0, 8 corners, 6 face centres, 4 interior points"
    again, _ = evidence_points(box, x0=[0.2, 0.0, 0.1], seed=0)
    np.testing.assert_array_equal(points, again)
    outside, kinds = evidence_points(box, x0=[9.0, 0.0, 0.0])      # x0 outside the region: not used
    assert "x0" not in kinds and not np.any(outside[:, 0] == 9.0) and len(outside) == 19


@pytest.mark.slow
def test_paper_repaireds_phi_drift_is_reported_as_drift():
    """Issue 23: on paper_repaired (every paper claim holds) e decays only like t^−0.71 and φ grows like t^+0.64,
    measured independently by the issue over 3200 s; over 1600 s the classes say drifting, with those exponents."""
    from helpers import design

    from nmpnn_design.closed_loop.options import SimulationOptions

    run = design("paper_repaired").simulate("L+ad-R", t_final=1600.0, options=SimulationOptions(wall_time=None))
    out = long_run_behaviour(run)
    assert out.label == "drifting" and not out.drift["phi"]["settled"]
    assert out.drift["phi"]["exponent"] == pytest.approx(0.64, abs=0.05)
    assert out.exponent == pytest.approx(-0.71, abs=0.05) and out.fit_r2["algebraic"] > 0.99


# ---------------------------------------------------------------------------------------
# the bands of the classes, the verdict and the horizon (hand cases)
# ---------------------------------------------------------------------------------------
def test_fates_are_one_class_far_from_every_threshold_and_several_on_one():
    from nmpnn_design.closed_loop.long_run import long_run_fates, mask_classes

    assert mask_classes(long_run_fates(run(0.3 * np.exp(-0.05 * T), phi=1.0 - np.exp(-T)))) == ("converged",)
    assert mask_classes(long_run_fates(run(0.3 * (1.0 + T) ** -0.71, phi=0.1 * (1.0 + T) ** 0.64))) == ("drifting",)
    # φ's last-quarter change exactly half the previous one: on the settling threshold SETTLING_RATIO = 0.5
    quarter = np.interp(T, [0, 200, 300, 400], [0.0, 0.0, 1.0, 1.5])
    assert set(mask_classes(long_run_fates(run(0.3 * np.exp(-0.05 * T), phi=quarter)))) == {"drifting", "converged"}


def test_a_fast_algebraic_decay_is_converged_and_a_slow_one_is_not():
    """Over a tail [T/2, T] t^−4 and e^{−4t/T} differ too little to tell apart: t^−4 is "converged" at its rate,
    t^−0.7 (the drift-coupled decay) "slowly converging" (SLOW_EXPONENT = 2)."""
    fast = long_run_behaviour(run(0.3 * (1.0 + T) ** -4.0))
    assert fast.label == "converged" and fast.exponent == pytest.approx(-4.0, abs=0.1)
    assert long_run_behaviour(run(0.3 * (1.0 + T) ** -0.7)).label == "slowly converging"


def test_an_error_reduced_100_dB_has_converged_and_a_creeping_parameter_has_settled():
    """The boost converter's long runs: |e| ends at 5e-6 of its start, decaying at the slow adaptation mode's
    7e-6 /s, while φ creeps by 1e-7: converged, not bounded, and no drift (CONVERGED_FRACTION, DRIFT_FLOOR)."""
    from nmpnn_design.closed_loop.long_run import long_run_fates, mask_classes

    e = 0.1 * np.exp(-T) + 5e-7 * np.exp(-7e-6 * T)
    out = long_run_behaviour(run(e, phi=1e-9 * T))
    assert out.label == "converged" and out.drift["phi"]["settled"]
    assert mask_classes(long_run_fates(run(e, phi=1e-9 * T))) == ("converged",)
    # the same decay at |e| = 5e-3: converged at its rate 7e-6 /s, but within SLOPE_BAND of not decaying at all
    slow = run(0.1 * np.exp(-T) + 5e-3 * np.exp(-7e-6 * T))
    assert long_run_behaviour(slow).label == "converged" and long_run_behaviour(slow).rate == pytest.approx(7e-6, rel=0.01)
    assert {"converged", "bounded"} <= set(mask_classes(long_run_fates(slow)))      # on a threshold: not decided


def test_the_verdict_of_long_runs_from_their_fates_and_the_points_they_reach():
    from nmpnn_design.closed_loop.long_run import LONG_RUN_CLASSES, long_run_verdict

    bit = {c: 1 << i for i, c in enumerate(LONG_RUN_CLASSES)}
    nan = float("nan")
    assert long_run_verdict([bit["converged"], bit["bounded"]], [0.9999, nan]) == (True, None)
    assert long_run_verdict([bit["converged"] | bit["slowly converging"]], [nan]) == (True, None)   # settles either way
    assert long_run_verdict([bit["converged"], bit["diverged"]], [0.9999, nan]) == (False, 1)
    assert long_run_verdict([bit["converged"]], [1.001]) == (False, 0)          # settles at an unstable point
    assert long_run_verdict([bit["converged"]], [1 - 1e-9]) == (None, None)       # within POINT_BAND of 1
    assert long_run_verdict([bit["drifting"], bit["converged"]], [nan, 0.99]) == (None, None)
    assert long_run_verdict([bit["drifting"] | bit["converged"]], [nan]) == (None, None)


def test_the_horizon_spans_five_time_constants_of_the_slowest_stable_point():
    from nmpnn_design.closed_loop.long_run import LONG_HORIZON_MAX, LONG_HORIZON_MIN, long_horizon

    Td = 0.01
    rho = np.exp(-Td / 50.0)                                                     # time constant 50 s
    assert long_horizon([1.001, rho, np.exp(-Td / 10.0), float("nan")], Td) == 250.0
    assert long_horizon([np.exp(-Td / 5.0)], Td) == LONG_HORIZON_MIN
    assert long_horizon([np.exp(-Td / 1e3)], Td) == LONG_HORIZON_MAX
    assert long_horizon([1.001, float("nan")], Td) == LONG_HORIZON_MAX         # nothing stable to wait for
    assert long_horizon([], Td) == LONG_HORIZON_MAX


# ---------------------------------------------------------------------------------------
# the library: paper_repaired drifts, tuned paper_repaired settles where the manifold is stable
# ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_long_runs_of_paper_repaired_drift_and_elsewhere_settle_at_stable_points():
    """Issue 23: paper_repaired (every paper claim holds) drifts (φ ~ t^0.7; its corner (−0.5, 2, 0.25) diverges,
    issue 29).  The case
    docs/cases/paper_repaired_settles_elsewhere.toml (v0.4.0's tuned paper_repaired: S*(φ0) unstable, ρ_t = 1.0116)
    converges exponentially, every run settling at φ ≈ 1–1.4 where ρ_t ≈ 0.99989 (the issue's independent runs:
    φ → 1.3654, |λ| = 0.99985): a manifold stable on one side only.  The rate the runs decay at is that of the point
    they settle at (within 50 %: the point moves along the manifold during the tail).  The current tuned design
    (docs/tuned/paper_repaired.toml) is stable at S*(φ0) and its runs settle at φ ≈ 0.3, ρ_t ≈ 0.9985, their rate
    the point's within 20 %."""
    from helpers import ROOT, design

    import nmpnn_design as nd
    from nmpnn_design.claims.theorem3 import analysed_runs
    from nmpnn_design.closed_loop.long_run import mask_classes

    drift = design("paper_repaired").long_runs
    analysed = analysed_runs(drift.kinds)
    assert all(mask_classes(drift.fates[i]) == ("drifting",) for i in analysed)
    assert all(drift.behaviours[i].drift["phi"]["exponent"] == pytest.approx(0.7, abs=0.1) for i in analysed)
    elsewhere = nd.Design(nd.load_spec(ROOT / "docs" / "cases" / "paper_repaired_settles_elsewhere.toml"))
    assert elsewhere.local_stability.holds is False
    for case, phi, radius, rtol in ((elsewhere, (0.9, 1.5), (0.9998, 0.99995), 0.5),
                                    (_tuned("paper_repaired"), (0.2, 0.5), (0.998, 0.999), 0.2)):
        runs = case.long_runs
        assert len(analysed_runs(runs.kinds)) == 3
        for i in analysed_runs(runs.kinds):
            behaviour, point = runs.behaviours[i], runs.reached[i]
            assert mask_classes(runs.fates[i]) == ("converged",)
            assert point.holds is True and phi[0] < point.phi < phi[1] and point.distance < 0.1
            assert radius[0] < point.transverse_spectral_radius < radius[1]
            assert behaviour.rate == pytest.approx(-point.rate, rel=rtol)
        assert all(p is None for i, p in enumerate(runs.reached) if i not in analysed_runs(runs.kinds))


def _tuned(name):
    from helpers import ROOT

    import nmpnn_design as nd

    return nd.Design(nd.load_spec(ROOT / "docs" / "tuned" / f"{name}.toml"))


@pytest.mark.slow
def test_a_basin_classified_by_rate_has_the_long_runs_classes_and_sees_the_drift_the_window_misses():
    """Issue 23 item 4: the basin sweep classifies by the same classes (``rates=True``), over the design's long-run
    horizon; each point's class and rate are those of the same run classified on its own (long_run_behaviour).
    paper_repaired: the fixed window counts its runs converged or bounded, the rates say every one drifts."""
    from helpers import design

    d = design("paper_repaired")
    basins = d.basins(2, laws=("L+ad-R",), rates=True, progress=False)
    assert basins.t_final == d.long_runs.t_final == 400.0
    from nmpnn_design.claims.theorem3 import certified_region

    sim = d.simulator()
    for i, x0 in enumerate(basins.initial_conditions):
        alone = long_run_behaviour(sim.run(x0, "L+ad-R", basins.t_final), region=certified_region(d.spec))
        assert basins.behaviour["L+ad-R"][i] == alone.label
        assert basins.rate["L+ad-R"][i] == pytest.approx(alone.rate, rel=1e-3)
        assert basins.exponent["L+ad-R"][i] == pytest.approx(alone.exponent, rel=1e-3)
    assert basins.behaviour_counts("L+ad-R")["drifting"] == 4
    assert set(basins.outcome["L+ad-R"]) <= {"converged", "bounded"}
    assert basins.to_dict()["runs"][0]["L+ad-R"]["behaviour"] == "drifting"
    plain = d.basins(2, laws=("L",), t_final=1.0, progress=False, rates=False)
    with pytest.raises(InputError, match="rates"):
        plain.behaviour_counts("L")
    import nmpnn_design as nd

    with pytest.raises(InputError, match="rates"):
        nd.plot_basins(plain, by="rate")
    plot = nd.plot_basins(basins)                       # by rate: the sweep classified by rate
    assert "4 drifting" in plot.axes[0].get_title()
    assert nd.plot_basins(plain).axes[0].get_title().count("converged") == 1       # by outcome


def test_the_basin_figure_colors_each_converged_point_by_its_measured_rate():
    """Issue 29 item 3: by rate (the default for a sweep with rates), each converged point carries its rate on a color
    scale (the color bar spans the measured rates); the other classes keep their colors."""
    import matplotlib

    matplotlib.use("Agg")
    import nmpnn_design as nd
    from nmpnn_design.closed_loop.basins import BasinCriteria, BasinResult

    ics = np.array([[0.1, 0.0], [0.2, 0.0], [0.1, 0.1], [0.2, 0.1]])
    law = "L+ad-R"
    basins = BasinResult(initial_conditions=ics, state_names=("z1", "eta"), axes=("z1", "eta"), laws=(law,),
                         outcome={law: np.array(["converged"] * 4)}, t_stop={law: np.full(4, 100.0)},
                         tail_max={law: np.zeros(4)}, reasons={law: ("",) * 4}, t_final=100.0, mode="delayed",
                         criteria=BasinCriteria(), wall_time=0.0, n_workers=1,
                         behaviour={law: np.array(["converged", "converged", "drifting", "diverged"])},
                         rate={law: np.array([0.1, 0.3, np.nan, np.nan])}, exponent={law: np.full(4, np.nan)})
    plot = nd.plot_basins(basins)
    converged = plot.artists["points"][list(nd.closed_loop.plots.BEHAVIOUR_COLORS).index("converged")]
    np.testing.assert_array_equal(converged.get_array(), [0.1, 0.3])
    bar = [ax for ax in plot.figure.axes if ax.get_ylabel().startswith("decay rate")]
    assert len(bar) == 1 and bar[0].get_ylim() == pytest.approx((0.1, 0.3))
    assert "1 drifting" in plot.axes[0].get_title() and "1 diverged" in plot.axes[0].get_title()
