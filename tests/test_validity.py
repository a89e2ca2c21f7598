"""Model validity on the operating set (issue 12, item 3): every model expression and its first
derivatives are proved finite on the set before any design step, or the spec is rejected with a
witness that plain numpy confirms independently."""

from __future__ import annotations

import time
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest
from helpers import variant

import nmpnn_design as nd
from nmpnn_design.core.errors import ModelValidityError, SpecError
from nmpnn_design.model.plant import NormalFormPlant, NormalFormSymbols
from nmpnn_design.model.spec import OperatingSets
from nmpnn_design.model.validity import check_model_validity
from nmpnn_design.proofs.interval import interval_eval


def _rejected(name="paper", **changes) -> SpecError:
    with pytest.raises(SpecError) as info:
        nd.load_spec(variant(name, **changes))
    return info.value


def _point(err) -> dict:
    assert isinstance(err, ModelValidityError)
    return err.result.witness["point"]


# b's failing part at the witness, written by hand in numpy (value or derivative)
FAILING = [
    # (b, extra changes, expected part, numpy evaluation of that part at the witness point)
    ("z2 + u + 1/(z1-z1)", {}, "value", lambda p: p["z2"] + p["u"] + np.float64(1.0) / np.float64(p["z1"] - p["z1"])),
    ("z2 + u + 1/z1", {}, "value", lambda p: p["z2"] + p["u"] + np.float64(1.0) / np.float64(p["z1"])),
    ("z2 + u + log(z1)", {}, "value", lambda p: p["z2"] + p["u"] + np.log(np.float64(p["z1"]))),
    ("z2 + u + sqrt(z1)", {"sets.z1": [-1.0, 1.0]}, None, None),   # checked below
    ("z2 + eta + u + sqrt(u)", {"sets.u": [0.0, 1.0]}, "d/du",
     lambda p: 1.0 + 0.5 / np.sqrt(np.float64(p["u"]))),
    ("z2 + u + 1/(z1 - 0.3)", {}, "value", lambda p: p["z2"] + p["u"] + 1.0 / (np.float64(p["z1"]) - 0.3)),
    ("z2 + u + exp(1000*z1)", {}, "value", lambda p: p["z2"] + p["u"] + np.exp(1000.0 * np.float64(p["z1"]))),
]


@pytest.mark.parametrize("b, changes, part, numpy_part", FAILING, ids=[c[0] for c in FAILING])
def test_non_finite_models_are_rejected_with_a_numpy_confirmed_witness(b, changes, part, numpy_part):
    err = _rejected(**{"plant.b": b, **changes})
    assert err.parameter == "plant.b"
    assert err.result.holds is False and err.result.parameter == "plant.b"
    p = _point(err)
    assert set(p) == {"z1", "z2", "eta", "u"}
    sets = variant("paper", **changes)["sets"]
    assert all(sets[k][0] <= v <= sets[k][1] for k, v in p.items())     # on the operating set
    assert "not finite" in str(err) and "z1 = " in str(err)
    with np.errstate(all="ignore"):
        if b == "z2 + u + sqrt(z1)":
            # sqrt of a negative z1 (nan), or its derivative 1/(2 sqrt(z1)) at z1 = 0 (inf)
            got = (np.sqrt(np.float64(p["z1"])) if err.result.witness["part"] == "value"
                   else 0.5 / np.sqrt(np.float64(p["z1"])))
            assert p["z1"] <= 0.0
        else:
            assert err.result.witness["part"] == part
            got = numpy_part(p)
    assert not np.isfinite(got)


def test_a_pole_no_float_hits_is_found_by_a_proved_sign_change():
    # 1/(z1^2 - 1/2) has poles at ±1/sqrt(2), which no float equals; numpy stays finite near them
    err = _rejected(**{"plant.b": "z2 + u + 1/(z1^2 - 0.5)"})
    assert err.parameter == "plant.b" and "pole" in str(err)
    w = err.result.witness
    a, c = w["point"]["z1"], w["point_other_side"]["z1"]
    assert np.nextafter(a, c) == c                                      # adjacent floats
    assert abs(abs(a) - 2 ** -0.5) < 1e-15
    assert (Fraction(a) ** 2 - Fraction(1, 2)) * (Fraction(c) ** 2 - Fraction(1, 2)) < 0   # exact
    assert w["value"] > 1e14                                            # |b| there, by CasADi


def test_an_overflowing_literal_is_a_spec_error_naming_the_parameter():
    err = _rejected(**{"plant.b": "z2 + u + 1e400"})
    assert err.parameter == "plant.b" and "overflows" in str(err) and err.position == 9
    assert _rejected(**{"model.bhat": "u + 2e308*y"}).parameter == "model.bhat"


def test_internal_dynamics_and_the_model_are_checked_too():
    # f_eta finite at the origin (the plant accepts it) but log(1 + z1) = -inf at z1 = -1
    err = _rejected(**{"plant.f_eta": ["z1 + 0.8*eta + log(1 + z1)"]})
    assert err.parameter == "plant.f_eta[0]"
    p = _point(err)
    with np.errstate(all="ignore"):
        assert set(p) == {"z1", "eta"} and not np.isfinite(np.log(1.0 + np.float64(p["z1"])))
    # the same through F, g and delta_eta
    err = _rejected(**{"plant.f_eta": None, "plant.F": [[0.8]], "plant.g": [1.0],
                       "plant.delta_eta": ["0.1*z1^2 + eta^2 + 0.01*z1/eta"]})
    assert err.parameter == "plant.delta_eta[0]" and _point(err)["eta"] == 0.0
    # model.bhat in (y, u): y ranges over the z1 set
    err = _rejected(**{"model.bhat": "u + 0.01*log(1 + y)", "model.bhat_inverse": None})
    assert err.parameter == "model.bhat" and _point(err)["y"] == -1.0


def test_the_inverse_is_checked_on_the_image_of_bhat():
    # b̂ = u^3 on u in [-5, 5]: v = b̂ takes negative values, where v^(1/3) is nan (C pow)
    err = _rejected(**{"model.bhat": "u^3", "model.bhat_inverse": "v^(1/3)"})
    assert err.parameter == "model.bhat_inverse"
    p = _point(err)
    assert set(p) == {"y", "u", "v"} and p["v"] == p["u"] ** 3
    with np.errstate(all="ignore"):
        value = np.power(np.float64(p["v"]), 1.0 / 3.0)
        slope = (1.0 / 3.0) * np.power(np.float64(p["v"]), -2.0 / 3.0)
    assert not (np.isfinite(value) and np.isfinite(slope))
    # b̂ = 2u + 11 >= 1 on the box, so (v^2 - 11 v)/(2 v) = (v - 11)/2 is only ever evaluated at
    # v >= 1: valid although it is undefined at v = 0 (the domain is the image of the box)
    spec = nd.load_spec(variant("paper", **{"model.bhat": "2*u + 11",
                                            "model.bhat_inverse": "(v^2 - 11*v)/(2*v)"}))
    assert spec.validity.holds is True and "model.bhat_inverse" in spec.validity.expressions


@pytest.mark.parametrize("b", ["z2 + u + 1/(1 + z1^2)", "z2 + u + log(2 + z1)", "z2 + u + sqrt(1 + z1^2)",
                               "z2 + eta + u + abs(z1)"])
def test_finite_models_load(b):
    spec = nd.load_spec(variant("paper", **{"plant.b": b}))
    assert spec.validity.holds is True and spec.validity.method == "proved"
    assert spec.validity.witness is None


def test_bisection_proves_what_one_interval_enclosure_cannot():
    # z1^2 - 2 z1 + 2 = (z1 - 1)^2 + 1 >= 1, but naively [0, 1] - [-2, 2] + 2 = [0, 5] contains 0
    b = "z2 + u + 1/(z1^2 - 2*z1 + 2)"
    z1 = ca.SX.sym("z1")
    naive = ca.Function("d", [z1], [1 / (z1 ** 2 - 2 * z1 + 2)])
    lo, hi = interval_eval(naive, [[-1.0]], [[1.0]])
    assert not (np.isfinite(lo[0, 0]) and np.isfinite(hi[0, 0]))     # one shot fails
    spec = nd.load_spec(variant("paper", **{"plant.b": b}))
    assert spec.validity.holds is True and spec.validity.method == "proved"
    assert spec.validity.n_boxes > len(spec.validity.expressions)     # it had to split


@pytest.mark.parametrize("name", ["paper", "paper_affine", "paper_repaired"])
def test_built_in_examples_are_proved_valid_quickly(name):
    t0 = time.perf_counter()
    spec = nd.load_example(name)
    assert spec.validity.holds is True and spec.validity.method == "proved"
    assert spec.validity.expressions == ("plant.b", "plant.f_eta[0]", "model.bhat",
                                         "model.bhat_inverse")
    assert spec.validity.elapsed_seconds < 0.5 and time.perf_counter() - t0 < 2.0
    assert spec.validity.to_dict()["holds"] is True


def _parts(b_text_sx, box):
    s = NormalFormSymbols(2, 1)
    z1, z2, eta, u = s.z[0], s.z[1], s.eta[0], s.u
    plant = NormalFormPlant.from_internal_dynamics(s, b_text_sx(z1, z2, eta, u), z1 + 0.8 * eta)
    full = nd.Box.from_ranges(box)
    return plant, OperatingSets(z=full.select(("z1", "z2")), eta=full.select(("eta",)),
                                u=full.select(("u",)))


BOX = {"z1": (-1, 1), "z2": (-2, 2), "eta": (-0.5, 0.5), "u": (-5, 5)}


def test_undecided_within_the_budget_is_accepted_with_a_stated_reason():
    # (z1 - 1/2)^2 + 1e-12 written expanded: finite (|b| <= 1e12) but the interval enclosure of
    # the expanded form needs boxes narrower than the bisection allows near z1 = 1/2
    plant, sets = _parts(lambda z1, z2, eta, u: z2 + u + 1 / (z1 ** 2 - z1 + 0.25 + 1e-12), BOX)
    res = check_model_validity(plant, sets, max_seconds=0.2)
    assert res.holds is None and res.method == "sampled" and res.undecided == ("plant.b",)
    assert "accepted" in res.reason and "plant.b" in res.reason
    assert res.elapsed_seconds < 1.0


def test_the_budget_is_work_not_time_so_a_slow_machine_decides_alike(monkeypatch):
    """Issue 27 item 5: with the default (a box count) the outcome is the same when the clock runs 1000 s per
    reading (an artificially slow, busy machine); a wall-clock cap, asked for, is what makes it differ."""
    from nmpnn_design.model import validity

    plant, sets = _parts(lambda z1, z2, eta, u: z2 + u + 1 / (z1 ** 2 - z1 + 0.25 + 1e-12), BOX)
    normal = check_model_validity(plant, sets, max_boxes=20_000)
    ticks = iter(range(0, 10**9, 1000))
    monkeypatch.setattr(validity.time, "perf_counter", lambda: float(next(ticks)))
    slow = check_model_validity(plant, sets, max_boxes=20_000)
    assert (normal.holds, normal.n_boxes, normal.undecided) == (slow.holds, slow.n_boxes, slow.undecided)
    assert normal.holds is None and "20000 boxes" in normal.reason and normal.n_boxes <= 20_000
    capped = check_model_validity(plant, sets, max_boxes=20_000, max_seconds=1.0)
    assert capped.n_boxes < normal.n_boxes
    for bad in (0, -1, 2.5, True):
        with pytest.raises(nd.InputError, match="max_boxes"):
            check_model_validity(plant, sets, max_boxes=bad)


def test_the_check_alone_returns_a_failing_verdict():
    plant, sets = _parts(lambda z1, z2, eta, u: z2 + u * ca.sqrt(z1), BOX)
    res = check_model_validity(plant, sets)
    assert res.holds is False and res.parameter == "plant.b"
    assert res.witness["point"]["z1"] <= 0.0
    with pytest.raises(nd.InputError, match="max_seconds"):
        check_model_validity(plant, sets, max_seconds=0)


@pytest.mark.parametrize("key, rng, message", [
    ("sets.u", [1.0, 1.0], "zero width"),
    ("sets.z1", [0.0, 0.0], "zero width"),
    ("sets.z1", [0.0, 1.0], "contain 0 in its interior"),
    ("sets.eta", [0.1, 0.5], "contain 0 in its interior"),
])
def test_degenerate_sets_are_rejected(key, rng, message):
    err = _rejected(**{key: rng})
    assert err.parameter == key and message in str(err)


def test_a_u_range_away_from_zero_is_meaningful():
    spec = nd.load_spec(variant("paper", **{"sets.u": [0.5, 5.0]}))
    assert spec.sets.u.range_of("u") == (0.5, 5.0) and spec.validity.holds is True
