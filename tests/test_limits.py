"""Size limits: the state count of the estimate against built controllers and the closed form of
the controller's layout, the built-in examples within the limits, specs above them refused before
anything is built (memory, simulation horizon, basin grid), the override, bad arguments."""

import casadi as ca
import pytest
from helpers import example_spec, variant

from nmpnn_design.controller.build import build_controller
from nmpnn_design.controller.limits import BYTES_PER_STATE_BUILD, MEMORY_LIMIT, TIME_LIMIT, check_size, estimate
from nmpnn_design.core.errors import InputError, SpecError
from nmpnn_design.core.validate import OVERRIDE_FLAG
from nmpnn_design.model.examples import EXAMPLES
from nmpnn_design.model.spec import load_spec

MAIN_JOB = {"export": True, "simulations": 3, "basin_points": 20}


def _reference():
    eta = ca.SX.sym("eta")
    return ca.Function("y_d", [eta], [-1.5 * eta])


def test_state_count_is_that_of_the_built_controller():
    # paper: n_L = n_ad = 2, n_T = 1, n_zeta = 7, m = 20 -> 2 + 2 + 20 + 140 + 1 + 20 + 140 + 1
    e = estimate(example_spec("paper"))
    assert (e.n_xc, e.n_zeta, e.hidden) == (326, 7, 20)
    # m = 3, n1 = 5 (n_zeta = 1 + 5 + 3 = 9): 2 + 2 + 3 + 27 + 1 + 3 + 27 + 1 = 66
    spec = load_spec(variant("paper", **{"nn.hidden": 3, "nn.n1": 5}))
    e = estimate(spec)
    assert (e.n_xc, e.n_zeta) == (66, 9)
    assert e.n_xc == build_controller(spec, reference=_reference()).n_xc
    assert e.stages["controller"]["memory_bytes"] == pytest.approx(BYTES_PER_STATE_BUILD * 66)
    assert e.holds is True and e.witness is None and "within the limits" in e.reason


@pytest.mark.parametrize("name", EXAMPLES)
def test_builtin_examples_are_within_the_limits_of_the_main_job(name):
    e = check_size(example_spec(name), **MAIN_JOB)
    assert e.holds is True and e.memory_bytes < MEMORY_LIMIT and e.seconds < TIME_LIMIT
    assert e.runs == 3 + 3 * 20**2 and set(e.stages) == {"controller", "export", "simulator",
                                                         "simulations", "basins"}


def test_the_testers_hundred_million_neurons_are_refused_before_building():
    spec = load_spec(variant("paper", **{"nn.hidden": 100_000_000}))
    with pytest.raises(SpecError) as exc:
        check_size(spec, export=True)
    assert exc.value.parameter == "nn.hidden"
    assert OVERRIDE_FLAG in str(exc.value) and "TB" in str(exc.value) and "1600000006" in str(exc.value)
    e = check_size(spec, export=True, override=True)        # the override returns the estimate
    assert e.holds is False and e.n_xc == 1_600_000_006 and e.memory_bytes > 1e13
    assert e.witness["stage"] in ("controller", "export") and e.to_dict()["parameter"] == "nn.hidden"


def test_long_horizons_wide_grids_and_long_delay_lines_name_their_parameter():
    paper = example_spec("paper")
    horizon = load_spec(variant("paper", **{"simulation.t_final": 2e5}))     # 2e7 samples per run
    with pytest.raises(SpecError) as exc:
        check_size(horizon, simulations=3)
    assert exc.value.parameter == "simulation.t_final"
    assert check_size(horizon).holds is True                # no simulation asked for: fine
    with pytest.raises(SpecError) as exc:
        check_size(paper, basin_points=200)                 # 120000 runs
    assert exc.value.parameter == "basin_points"
    line = load_spec(variant("paper", **{"nn.hidden": 2, "nn.n1": 10_000_000}))
    with pytest.raises(SpecError) as exc:
        check_size(line)
    assert exc.value.parameter == "nn.n1"
    tight = estimate(paper, memory_limit=1e6)               # the limits are arguments
    assert tight.holds is False and "exceeds" in tight.reason


def test_limits_reject_bad_arguments():
    spec = example_spec("paper")
    for kwargs, parameter in (({"simulations": -1}, "simulations"), ({"basin_points": 1.5}, "basin_points"),
                              ({"export": "yes"}, "export"), ({"override": 1}, "override")):
        with pytest.raises(InputError) as exc:
            check_size(spec, **kwargs)
        assert exc.value.parameter == parameter
    with pytest.raises(InputError) as exc:
        estimate("paper")
    assert exc.value.parameter == "spec"
