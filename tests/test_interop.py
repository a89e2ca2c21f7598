"""python-control interop both ways (issue 15 item 4).

Into the toolbox: a ``StateSpace`` is converted exactly on its realization (floats as
their binary values, exact characteristic polynomials; references: hand-derived TFs and
``control.ss2tf``); back out: ``to_control()`` objects whose responses match the exact TFs;
the closed loop as a ``control.nlsys`` whose ``input_output_response`` (zero-order hold of
the delay line) reproduces ``Simulator.run`` with CVODES for law "L".
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from nmpnn_design.core.errors import InputError
from nmpnn_design.error_dynamics.linear import error_dynamics
from nmpnn_design.error_dynamics.spr.decision import spr_test
from nmpnn_design.error_dynamics.spr.kyp import kyp_certificate
from nmpnn_design.error_dynamics.transfer import RationalTF, as_rational, statespace_tf

control = pytest.importorskip("control")

# (s + 3)/(s^2 + 3s + 2) in controllable canonical form
SS = control.ss([[0.0, 1.0], [-2.0, -3.0]], [[0.0], [1.0]], [[3.0, 1.0]], [[0.0]])


def test_statespace_to_exact_tf():
    tf = as_rational(SS)
    assert tf == RationalTF((Fraction(1), Fraction(3)), (Fraction(1), Fraction(3), Fraction(2)))
    # floats are the binary numbers they are: -0.1 is not -1/10
    tf = statespace_tf([[-0.1]], [1.0], [1.0], 0.5)
    assert tf.den == (1, Fraction(0.1)) and tf.num == (Fraction(1, 2), Fraction(0.1) / 2 + 1)
    # against python-control's float conversion of a random realization
    rng = np.random.default_rng(3)
    A, B, C = rng.normal(size=(4, 4)) - 3 * np.eye(4), rng.normal(size=(4, 1)), rng.normal(size=(1, 4))
    exact = as_rational(control.ss(A, B, C, [[0.2]]))
    ref = control.ss2tf(control.ss(A, B, C, [[0.2]]))
    for s in (0.3j, 1.0 + 2j, 5j):
        assert complex(exact(s)) == pytest.approx(complex(ref(s)), rel=1e-10)


def test_hidden_mode_kept_as_common_factor():
    # mode -2 uncontrollable: N/D = (s + 2)/((s + 1)(s + 2)) exactly
    tf = as_rational(control.ss(np.diag([-1.0, -2.0]), [[1.0], [0.0]], [[1.0, 1.0]], [[0.0]]))
    assert tf.common_factor() == (1, 2) and tf.reduced().den == (1, 1)


def test_mimo_and_discrete_statespace_rejected():
    with pytest.raises(InputError, match="SISO") as exc:
        as_rational(control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2))), name="L")
    assert exc.value.parameter == "L"
    with pytest.raises(InputError, match="continuous"):
        as_rational(control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1))


def test_kyp_certificate_of_a_statespace_and_back():
    G = control.ss([[0.0, 1.0], [-2.0, -3.0]], [[0.0], [1.0]], [[1.0, 1.0]], [[0.0]])  # (s+1)/(s^2+3s+2)
    cert = kyp_certificate(G)
    assert cert.holds is True and cert.agrees and spr_test(G).holds
    back = cert.to_control()
    assert isinstance(back, control.StateSpace)
    for s in (0.5j, 2j):   # the realization given back realizes the reduced 1/(s + 2)
        assert complex(back(s)) == pytest.approx(1 / (s + 2), rel=1e-12)
    bad = kyp_certificate(control.ss(control.tf([1, -1], [1, 4, 4])))   # not SPR
    assert bad.holds is False and bad.agrees


def test_error_dynamics_accepts_statespace_and_gives_control_objects():
    L, G_ad, T = ([18, 16, 12], [1, 8, 18]), ([1, 2], [1, 3, 5]), [1, 1]
    ref = error_dynamics(2, L, G_ad, T)
    ed = error_dynamics(2, control.ss(control.tf(*L)), control.ss(control.tf(*G_ad)), T)
    assert ed.G == ref.G and ed.Gbar == ref.Gbar
    objs = ed.to_control()
    assert isinstance(objs["realization"], control.StateSpace)
    for key in ("G", "Gbar", "L", "G_ad"):
        assert isinstance(objs[key], control.TransferFunction)
    for s in (0.1j, 1j, 3 + 1j):
        assert complex(objs["realization"](s)) == pytest.approx(complex(ed.Gbar(s)), rel=1e-9)
        assert complex(objs["L"](s)) == pytest.approx(complex(np.polyval(L[0], s) /
                                                              np.polyval(L[1], s)), rel=1e-12)


def test_nlsys_reproduces_the_simulator_for_law_L():
    import nmpnn_design as nd
    from nmpnn_design.closed_loop.interop import closed_loop_nlsys, nlsys_response
    from nmpnn_design.closed_loop.options import SimulationOptions
    from nmpnn_design.closed_loop.simulate import Simulator

    spec = nd.load_example("boost_converter")   # r = 1, one internal state
    sim = Simulator(spec.plant, nd.Design(spec).controller(),
                    SimulationOptions(integrator="cvodes", rtol=1e-11, atol=1e-13))
    x0 = [spec.simulation.x0[n] for n in spec.plant.state_names]
    res = sim.run(x0, "L", 0.1)
    assert res.status == "ok"
    model = closed_loop_nlsys(sim, "L")
    assert isinstance(model, control.NonlinearIOSystem)
    assert model.ninputs == sim.closed_loop.n_taps and model.noutputs == 2
    out = nlsys_response(sim, x0, "L", 0.1, model=model)
    assert out["t"] == pytest.approx(res.t)
    assert np.max(np.abs(out["x"] - res.x)) < 1e-6
    assert np.max(np.abs(out["u"] - res.u)) < 1e-6
    assert abs(res.u[-1] - res.u[0]) > 1e-3    # the loop moved: not a trivial agreement
