"""Normal-form plant (eq. 1): derived linear part, Assumptions 1 and 2, validation."""

import math

import casadi as ca
import numpy as np
import pytest
from helpers import example_spec
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import AssumptionError, InputError, NmpnnError
from nmpnn_design.core.sets import Box
from nmpnn_design.model.plant import NormalFormPlant, NormalFormSymbols, check_stabilizability


def paper_plant(affine=False):
    s = NormalFormSymbols(2, 1)
    z1, z2, eta, u = s.z[0], s.z[1], s.eta[0], s.u
    b = z2 + eta + u - (ca.exp(-z1 ** 2) * u if affine else ca.exp(-z1 ** 2 * u))
    return NormalFormPlant.from_internal_dynamics(s, b, z1 + 0.8 * eta + 0.1 * z1 ** 2 + eta ** 2)


def test_derived_linear_part_of_paper_example_equals_hand_values():
    plant = paper_plant()
    assert plant.F.tolist() == [[0.8]]
    assert plant.g.tolist() == [1.0]
    rng = np.random.default_rng(0)
    for z1, eta in rng.uniform(-3, 3, size=(50, 2)):
        got = float(plant.delta_eta_function(z1, eta))
        assert got == pytest.approx(0.1 * z1 ** 2 + eta ** 2, rel=1e-14, abs=1e-15)


def test_spec_example_gives_the_same_plant():
    spec = example_spec("paper")
    assert spec.plant.F.tolist() == [[0.8]] and spec.plant.g.tolist() == [1.0]
    x = np.array([0.3, -0.2, 0.4])
    xdot, y = spec.plant.dynamics_function(x, 0.7)
    z1, z2, eta, u = 0.3, -0.2, 0.4, 0.7
    expected = [z2, z2 + eta + u - math.exp(-z1 ** 2 * u), z1 + 0.8 * eta + 0.1 * z1 ** 2 + eta ** 2]
    np.testing.assert_allclose(np.array(xdot).ravel(), expected, rtol=1e-14)
    assert float(y) == z1


def test_derivative_of_b_matches_the_papers_printed_formula_for_the_nonaffine_reading():
    plant = paper_plant()
    rng = np.random.default_rng(2)
    for z1, z2, eta, u in rng.uniform(-2, 2, size=(30, 4)):
        got = float(plant.db_du_function([z1, z2], eta, u))
        assert got == pytest.approx(1 + z1 ** 2 * math.exp(-z1 ** 2 * u), rel=1e-13)


BOX = Box.from_ranges({"z1": (-1, 1), "z2": (-2, 2), "eta": (-0.5, 0.5), "u": (-5, 5)})


def test_assumption2_holds_for_the_nonaffine_reading():
    result = paper_plant().check_input_sign(BOX)
    assert result.holds and result.sign == 1
    assert result.min_abs_value == pytest.approx(1.0, abs=1e-9)  # attained at z1 = 0
    assert result.method == "proved"
    assert 0.99 < result.proved_lower_bound <= 1.0               # inf over the box is exactly 1


def test_assumption2_fails_for_the_printed_reading_with_a_witness_at_z1_zero():
    result = paper_plant(affine=True).check_input_sign(BOX)
    assert not result.holds
    assert result.witness["z1"] == 0.0
    assert result.witness_value == 0.0


def test_assumption2_witness_on_a_box_not_centered_at_zero():
    box = Box.from_ranges({"z1": (-0.3, 1.2), "z2": (0, 1), "eta": (0, 1), "u": (1, 2)})
    result = paper_plant(affine=True).check_input_sign(box)
    assert not result.holds and result.witness["z1"] == 0.0 and result.sign == 1


def test_assumption2_sign_change_is_found():
    s = NormalFormSymbols(1, 1)
    plant = NormalFormPlant.from_linear_part(s, s.u * (s.z[0] - 0.37) + s.u ** 3 / 30, [[1.0]], [1.0], 0)
    # db/du = z1 - 0.37 + u^2/10: negative for z1 < 0.37 - u^2/10
    result = plant.check_input_sign(Box.from_ranges({"z1": (0, 1), "eta": (0, 1), "u": (-1, 1)}))
    assert not result.holds
    w = result.witness
    assert result.witness_value == pytest.approx(w["z1"] - 0.37 + w["u"] ** 2 / 10, abs=1e-12)
    assert np.sign(result.witness_value) != result.sign


def test_assumption2_needs_a_bounded_u_range():
    plant = paper_plant()
    with pytest.raises(InputError, match="u"):
        plant.check_input_sign(Box.from_ranges({"z1": (-1, 1), "z2": (-1, 1), "eta": (-1, 1)}))
    with pytest.raises(InputError, match="finite"):
        Box.from_ranges({"u": (-math.inf, math.inf)})


def test_stabilizability_pbh_names_the_offending_eigenvalue():
    s = NormalFormSymbols(1, 2)
    F = [[1.0, 0.0], [0.0, -2.0]]
    with pytest.raises(AssumptionError) as info:
        NormalFormPlant.from_linear_part(s, s.u, F, [0.0, 1.0], [0, 0])
    assert "eigenvalue 1" in str(info.value)
    assert info.value.result.witness_eigenvalue == pytest.approx(1.0)
    # the stable mode being uncontrollable is fine (stabilizable, not controllable)
    plant = NormalFormPlant.from_linear_part(s, s.u, F, [1.0, 0.0], [0, 0])
    assert plant.stabilizability.holds


def test_stabilizability_agrees_with_controllability_rank_for_random_pairs():
    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(1, 4))
        F = rng.normal(size=(n, n))
        g = rng.normal(size=n)
        # a random pair is controllable (hence stabilizable) almost surely
        ctrb = np.column_stack([np.linalg.matrix_power(F, i) @ g for i in range(n)])
        assert np.linalg.matrix_rank(ctrb) == n
        assert check_stabilizability(F, g).holds


def test_complex_unstable_uncontrollable_pair_is_caught():
    # oscillator with Re = 0.5 decoupled from g
    F = np.array([[0.5, 2.0, 0.0], [-2.0, 0.5, 0.0], [0.0, 0.0, 1.0]])
    res = check_stabilizability(F, [0.0, 0.0, 1.0])
    assert not res.holds and abs(res.witness["eigenvalue"].imag) == pytest.approx(2.0)


def test_f_eta_must_vanish_at_the_origin():
    s = NormalFormSymbols(2, 1)
    with pytest.raises(InputError) as info:
        NormalFormPlant.from_internal_dynamics(s, s.u, s.z[0] + s.eta[0] + 0.3)
    assert info.value.parameter == "f_eta"


def test_two_dimensional_internal_dynamics_are_derived():
    s = NormalFormSymbols(1, 2)
    z1, e1, e2 = s.z[0], s.eta[0], s.eta[1]
    f = ca.vertcat(e2 + z1 * e1, -e1 + 2 * e2 + 3 * z1 + ca.sin(e1) - e1 + e2 ** 3)
    plant = NormalFormPlant.from_internal_dynamics(s, s.u, f)
    # hand: d/deta at 0 of (e2 + z1 e1, -e1 + 2 e2 + 3 z1 + sin e1 - e1 + e2^3) = [[0,1],[-1,2]]
    np.testing.assert_allclose(plant.F, [[0, 1], [-1, 2]], atol=1e-15)
    np.testing.assert_allclose(plant.g, [0, 3], atol=1e-15)
    d = np.array(plant.delta_eta_function(0.4, [0.2, -0.1])).ravel()
    np.testing.assert_allclose(d, [0.4 * 0.2, math.sin(0.2) - 0.2 + (-0.1) ** 3], rtol=1e-14)


@pytest.mark.parametrize("kwargs, parameter", [
    (dict(F=[[1.0, 0.0]], g=[1.0], delta_eta=0), "F"),
    (dict(F=[[1.0]], g=[1.0, 2.0], delta_eta=0), "g"),
    (dict(F=[[np.nan]], g=[1.0], delta_eta=0), "F"),
    (dict(F=[[1.0]], g=[np.inf], delta_eta=0), "g"),
    (dict(F=[[1.0]], g=[1.0], delta_eta=[0, 0]), "delta_eta"),
    (dict(F="a", g=[1.0], delta_eta=0), "F"),
])
def test_bad_shapes_and_values_name_the_parameter(kwargs, parameter):
    s = NormalFormSymbols(2, 1)
    with pytest.raises(InputError) as info:
        NormalFormPlant.from_linear_part(s, s.u, **kwargs)
    assert info.value.parameter == parameter


def test_expressions_may_only_use_their_symbols():
    s = NormalFormSymbols(2, 1)
    with pytest.raises(InputError, match="u"):
        NormalFormPlant.from_linear_part(s, s.u, [[-1.0]], [1.0], s.u * s.eta[0])
    with pytest.raises(InputError, match="z2"):
        NormalFormPlant.from_internal_dynamics(s, s.u, s.z[1] + s.eta[0])
    foreign = ca.SX.sym("w")
    with pytest.raises(InputError, match="w"):
        NormalFormPlant.from_linear_part(s, s.u + foreign, [[-1.0]], [1.0], 0)
    with pytest.raises(InputError, match="MX"):
        NormalFormPlant.from_linear_part(s, ca.MX.sym("u"), [[-1.0]], [1.0], 0)


def test_symbols_validate_dimensions():
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(InputError):
            NormalFormSymbols(bad, 1)


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5))


@settings(max_examples=150, deadline=None)
@given(F=st.lists(st.lists(finite_or_not, min_size=0, max_size=3), min_size=0, max_size=3),
       g=st.lists(finite_or_not, min_size=0, max_size=3),
       n_eta=st.integers(1, 3))
def test_random_shapes_nan_and_inf_raise_only_package_errors(F, g, n_eta):
    s = NormalFormSymbols(1, n_eta)
    try:
        plant = NormalFormPlant.from_linear_part(s, s.u, F, g, [0] * n_eta)
    except NmpnnError:
        return
    assert plant.F.shape == (n_eta, n_eta) and np.all(np.isfinite(plant.F))


def test_assumption2_is_a_result_at_construction_when_a_box_is_given():
    s = NormalFormSymbols(2, 1)
    z1, eta, u = s.z[0], s.eta[0], s.u
    plant = NormalFormPlant.from_internal_dynamics(s, s.z[1] + u - ca.exp(-z1 ** 2) * u,
                                                   z1 + 0.8 * eta, box=BOX)
    assert plant.input_sign is not None and not plant.input_sign.holds
    assert plant.input_sign.witness["z1"] == 0.0
    assert paper_plant().input_sign is None


def test_pbh_decisions_have_a_band():
    """Issue 21 item 1: an eigenvalue on the imaginary axis (computed Re = ±1e-17 on different machines) is tested
    whatever the sign of its rounding, and an uncontrollable one there is undecided, not a coin toss."""
    rotation = np.array([[0.0, 1.0], [-1.0, 0.0]])
    assert check_stabilizability(rotation, [0.0, 1.0]).holds is True
    marginal = check_stabilizability(rotation, [0.0, 0.0])
    assert marginal.holds is None and "imaginary axis" in marginal.reason
    assert check_stabilizability(rotation + 1e-12 * np.eye(2), [0.0, 0.0]).holds is None     # within the band
    unstable = check_stabilizability(rotation + 1e-3 * np.eye(2), [0.0, 0.0])
    assert unstable.holds is False and unstable.witness is not None
    assert check_stabilizability(rotation - 1e-3 * np.eye(2), [0.0, 0.0]).holds is True       # stable: not tested
