"""Long-horizon classes by rate (issue 23 item 4, closed_loop.long_run): hand-made runs whose rates are known in
closed form — e^{-0.5 t}, (1 + t)^{-0.7}, a sustained oscillation, an error that decays while φ grows like
t^{0.64} (the paper_repaired drift the issue measured), a settling parameter, a stopped run."""

import numpy as np
import pytest

from nmpnn_design.closed_loop.long_run import LONG_RUN_CLASSES, long_run_behaviour
from nmpnn_design.closed_loop.result import SimulationResult
from nmpnn_design.core.errors import InputError

T = np.linspace(0.0, 400.0, 40001)


def run(e, status="ok", **signals):
    t_stop = T[-1] if status == "ok" else 50.0
    keep = T <= t_stop
    return SimulationResult(t=T[keep], x=np.column_stack([e[keep], np.zeros(keep.sum())]), state_names=("z1", "eta"),
                            u=np.zeros(keep.sum()), signals={"e": e[keep], **{k: v[keep] for k, v in signals.items()}},
                            status=status, reason="" if status == "ok" else "state exceeds the bound", t_stop=t_stop,
                            t_final=T[-1], mode="delayed", law="L+ad-R", law_vector=(1.0, 1.0), Td=0.01,
                            x0=np.zeros(2))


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
    assert long_run_behaviour(run(np.exp(0.1 * T), status="diverged")).label == "diverged"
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
    """Issue 23: paper_repaired (every paper claim holds) drifts (φ ~ t^0.7).  The case
    docs/cases/paper_repaired_settles_elsewhere.toml (v0.4.0's tuned paper_repaired: S*(φ0) unstable, ρ_t = 1.0116)
    converges exponentially, every run settling at φ ≈ 1–1.4 where ρ_t ≈ 0.99989 (the issue's independent runs:
    φ → 1.3654, |λ| = 0.99985): a manifold stable on one side only.  The rate the runs decay at is that of the point
    they settle at (within 50 %: the point moves along the manifold during the tail).  The current tuned design
    (docs/tuned/paper_repaired.toml) is stable at S*(φ0) and its runs settle at φ ≈ 0.3, ρ_t ≈ 0.9985, their rate
    the point's within 20 %."""
    from helpers import ROOT, design

    import nmpnn_design as nd
    from nmpnn_design.closed_loop.long_run import mask_classes

    drift = design("paper_repaired").long_runs
    assert drift.holds is None and all(mask_classes(m) == ("drifting",) for m in drift.fates)
    assert all(b.drift["phi"]["exponent"] == pytest.approx(0.7, abs=0.1) for b in drift.behaviours)
    elsewhere = nd.Design(nd.load_spec(ROOT / "docs" / "cases" / "paper_repaired_settles_elsewhere.toml"))
    assert elsewhere.local_stability.holds is False
    for case, phi, radius, rtol in ((elsewhere, (0.9, 1.5), (0.9998, 0.99995), 0.5),
                                    (_tuned("paper_repaired"), (0.2, 0.5), (0.998, 0.999), 0.2)):
        runs = case.long_runs
        assert runs.holds is True and all(mask_classes(m) == ("converged",) for m in runs.fates)
        for behaviour, point in zip(runs.behaviours, runs.reached):
            assert point.holds is True and phi[0] < point.phi < phi[1] and point.distance < 0.1
            assert radius[0] < point.transverse_spectral_radius < radius[1]
            assert behaviour.rate == pytest.approx(-point.rate, rel=rtol)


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
    sim = d.simulator()
    for i, x0 in enumerate(basins.initial_conditions):
        alone = long_run_behaviour(sim.run(x0, "L+ad-R", basins.t_final))
        assert basins.behaviour["L+ad-R"][i] == alone.label
        assert basins.rate["L+ad-R"][i] == pytest.approx(alone.rate, rel=1e-3)
        assert basins.exponent["L+ad-R"][i] == pytest.approx(alone.exponent, rel=1e-3)
    assert basins.behaviour_counts("L+ad-R")["drifting"] == 4
    assert set(basins.outcome["L+ad-R"]) <= {"converged", "bounded"}
    assert basins.to_dict()["runs"][0]["L+ad-R"]["behaviour"] == "drifting"
    plain = d.basins(2, laws=("L",), t_final=1.0, progress=False)
    with pytest.raises(InputError, match="rates"):
        plain.behaviour_counts("L")
    import nmpnn_design as nd

    with pytest.raises(InputError, match="rates"):
        nd.plot_basins(plain, by="rate")
    plot = nd.plot_basins(basins, by="rate")
    assert "4 drifting" in plot.axes[0].get_title()
