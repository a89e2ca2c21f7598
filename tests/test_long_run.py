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
