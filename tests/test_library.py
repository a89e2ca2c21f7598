"""The plant library (nmpnn_design/model/examples/*.toml, docs/plant-library.md).

Independent references: each literature plant's original model is written here by hand from the
source's equations (one function per model, usable with numpy and with CasADi); the tests
simulate it and the toolbox's normal form from corresponding initial states under the same input
signal and compare y(t) and the coordinate map, check the relative degree by differentiating y
along the original model, and compare the zeros of the linearised original (python-control)
with the eigenvalues of the normal form's F and with the closed forms of the spec comments.
"""

import json
import math

import casadi as ca
import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import nmpnn_design as nd
from nmpnn_design import cli
from nmpnn_design.claims.registry import by_key
from nmpnn_design.model.examples import EXAMPLES, example_summaries

#: name: (r, dim eta, affine in u, zero-dynamics eigenvalues from the spec's comments)
LIBRARY = {
    "van_de_vusse": (1, 1, True, [5.0]),
    "boost_converter": (1, 1, True, [0.5]),
    "cart_pendulum_linear": (2, 2, True, [-math.sqrt(19.62), math.sqrt(19.62)]),
    "pvtol_lateral": (2, 2, True, [-2.0, 2.0]),
    "flexible_joint_inverted": (2, 2, True, [-1.0, 1.0]),
    "two_internal_states": (2, 2, False, [-1.0, 0.5]),
    "three_internal_states": (2, 3, False, [-2.0, -1.0, 0.5]),
    "relative_degree_3": (3, 1, True, [0.3]),
    "relative_degree_4": (4, 1, False, [0.5]),
    "input_sign_changes": (2, 1, True, [0.8]),
}


# ---------------------------------------------------------------------------------------
# the original models, by hand from the sources (lib = numpy or casadi)
# ---------------------------------------------------------------------------------------
def van_de_vusse(x, u, lib=np):
    """Isothermal van de Vusse CSTR; x = (C_A, C_B), u = D; k1 = 5, k2 = 10, k3 = 1, C_Af = 10."""
    ca_, cb = x[0], x[1]
    return [-5 * ca_ - ca_ ** 2 + u * (10 - ca_), 5 * ca_ - 10 * cb - u * cb]


def boost(x, u, lib=np):
    """Normalised boost converter; x = (x1 current, x2 voltage), u = mu = 1 - duty ratio, Q = 2."""
    return [-u * x[1] + 1, u * x[0] - x[1] / 2]


CART = dict(M=1.0, m=0.1, l=0.5, g=9.81)


def cart_pendulum_linear(x, u, lib=np):
    """(M + m) x'' + m l th'' = u, x'' + l th'' = g th (the linearised balance system);
    x = (x, th, x', th')."""
    M, m, l, g = CART["M"], CART["m"], CART["l"], CART["g"]
    # solve [[M + m, m l], [1, l]] [x'', th''] = [u, g th] by Cramer's rule (det = M l)
    det = M * l
    xdd = (l * u - m * l * g * x[1]) / det
    thdd = ((M + m) * g * x[1] - u) / det
    return [x[2], x[3], xdd, thdd]


def cart_pendulum_nonlinear(x, u, lib=np):
    """(M + m) x'' + m l (th'' cos th - th'^2 sin th) = u, l th'' = g sin th - x'' cos th."""
    M, m, l, g = CART["M"], CART["m"], CART["l"], CART["g"]
    th, thd = x[1], x[3]
    c, s = lib.cos(th), lib.sin(th)
    # (M + m) x'' + m l th'' c = u + m l thd^2 s,  c x'' + l th'' = g s
    det = (M + m) * l - m * l * c * c
    rhs1, rhs2 = u + m * l * thd ** 2 * s, g * s
    xdd = (l * rhs1 - m * l * c * rhs2) / det
    thdd = ((M + m) * rhs2 - c * rhs1) / det
    return [x[2], x[3], xdd, thdd]


EPS = 0.25


def pvtol_lateral(x, u, lib=np):
    """x'' = -th + eps u, th'' = u (g = 1, hover); x = (x, th, x', th')."""
    return [x[2], x[3], -x[1] + EPS * u, u]


FLEX = dict(Jl=1.0, Jm=1.0, mgL=2.0, k=1.0)


def flexible_joint(x, u, lib=np):
    """J_l q1'' - m g L sin q1 + k (q1 - q2) = 0, J_m q2'' - k (q1 - q2) = u; x = (q1, q2, q1', q2')."""
    Jl, Jm, mgL, k = FLEX["Jl"], FLEX["Jm"], FLEX["mgL"], FLEX["k"]
    return [x[2], x[3], (mgL * lib.sin(x[0]) - k * (x[0] - x[1])) / Jl, (u + k * (x[0] - x[1])) / Jm]


#: name: (model, output index, map original state -> normal-form state (z, eta), operating point
#: (x*, u*), input signal u(t), original initial state, horizon)
LITERATURE = {
    "van_de_vusse": (
        van_de_vusse, 1,
        lambda x: [x[1] - 1.25, (10 - x[0]) / x[1] - 4.8],
        ([4.0, 1.25], 6.0), lambda t: 6.0 + 1.5 * math.sin(3 * t), [4.3, 1.2], 2.0),
    "boost_converter": (
        boost, 1,
        lambda x: [x[1] - 2.0, (x[0] ** 2 + x[1] ** 2) / 2 - 4.0],
        ([2.0, 2.0], 0.5), lambda t: 0.5 + 0.1 * math.sin(2 * t), [2.2, 1.9], 5.0),
    "cart_pendulum_linear": (
        cart_pendulum_linear, 0,
        lambda x: [x[0], x[2], x[0] + CART["l"] * x[1], x[2] + CART["l"] * x[3]],
        ([0.0] * 4, 0.0), lambda t: 0.5 * math.sin(5 * t), [0.05, 0.02, 0.0, -0.1], 1.0),
    "pvtol_lateral": (
        pvtol_lateral, 0,
        lambda x: [x[0], x[2], x[0] - EPS * x[1], x[2] - EPS * x[3]],
        ([0.0] * 4, 0.0), lambda t: 0.3 * math.cos(4 * t), [0.02, 0.04, 0.0, 0.1], 1.5),
    "flexible_joint_inverted": (
        flexible_joint, 1,
        lambda x: [x[1], x[3], x[0], x[2]],
        ([0.0] * 4, 0.0), lambda t: 0.4 * math.sin(3 * t), [0.1, -0.05, 0.0, 0.2], 2.0),
}


def normal_form(name):
    return nd.load_example(name).plant


def simulate_both(name):
    model, out, to_nf, (x_star, u_star), u_of_t, x0, t_f = LITERATURE[name]
    plant = normal_form(name)
    f_nf = plant.dynamics_function
    t_eval = np.linspace(0.0, t_f, 41)
    orig = solve_ivp(lambda t, x: model(x, u_of_t(t)), (0, t_f), x0, t_eval=t_eval,
                     rtol=1e-11, atol=1e-12, method="DOP853")
    nf = solve_ivp(lambda t, x: np.array(f_nf(x, u_of_t(t) - u_star)[0]).ravel(), (0, t_f),
                   to_nf(x0), t_eval=t_eval, rtol=1e-11, atol=1e-12, method="DOP853")
    assert orig.success and nf.success
    return orig, nf, out, to_nf


# ---------------------------------------------------------------------------------------
# registration and listing
# ---------------------------------------------------------------------------------------
def test_the_library_has_every_advertised_class():
    """≥ 8 plants beyond the paper's; r = 1..4; 1, 2, 3 internal states; affine and non-affine."""
    assert set(LIBRARY) <= set(EXAMPLES) and len(LIBRARY) >= 8
    assert {v[0] for v in LIBRARY.values()} == {1, 2, 3, 4}
    assert {v[1] for v in LIBRARY.values()} == {1, 2, 3}
    assert {v[2] for v in LIBRARY.values()} == {True, False}


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_plant_loads_with_its_advertised_structure(name):
    r, n_eta, affine, eigs = LIBRARY[name]
    spec = nd.load_example(name)
    plant = spec.plant
    assert spec.name == name and (plant.r, plant.n_eta) == (r, n_eta)
    d2 = ca.jacobian(ca.jacobian(plant.b, plant.u), plant.u)
    if affine:
        assert ca.simplify(d2).is_zero()               # ∂²b/∂u² ≡ 0 symbolically
    else:                                              # non-zero at some point of the box
        fn = ca.Function("d2", [plant.z, plant.eta, plant.u], [d2])
        rng = np.random.default_rng(1)
        full = spec.sets.full
        pts = rng.uniform(full.lower, full.upper, size=(50, full.lower.size))
        assert max(abs(float(fn(p[:r], p[r:r + n_eta], p[-1]))) for p in pts) > 1e-3
    assert np.allclose(np.sort_complex(np.linalg.eigvals(plant.F)), np.sort_complex(eigs), atol=1e-9)
    assert max(np.real(eigs)) > 0                      # non-minimum phase (unstable zero dynamics)
    # the equilibrium: f_eta(0, 0) = 0 (checked by the loader) and b(0, 0, u*) = 0 for some u* in range
    b0 = ca.Function("b0", [plant.u], [ca.substitute(plant.b, ca.vertcat(plant.z, plant.eta),
                                                     ca.DM.zeros(r + n_eta))])
    u_lo, u_hi = spec.sets.u.range_of("u")
    grid = np.linspace(u_lo, u_hi, 401)
    values = np.array([float(b0(v)) for v in grid])
    assert np.min(np.abs(values)) < 0.02 or np.any(np.sign(values[1:]) != np.sign(values[:-1]))


def test_example_summaries_match_the_specs():
    summaries = {s.name: s for s in example_summaries()}
    assert tuple(summaries) == EXAMPLES
    for name, (r, n_eta, affine, _) in LIBRARY.items():
        s = summaries[name]
        assert (s.r, s.n_eta, s.affine) == (r, n_eta, affine)
        assert s.description == nd.load_example(name).description and s.description
    assert summaries["paper"].affine is False and summaries["paper_affine"].affine is True


def test_cli_example_list_prints_every_example(capsys):
    assert cli.main(["example", "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert set(rows) == set(EXAMPLES)
    for name, (r, n_eta, affine, _) in LIBRARY.items():
        assert rows[name][1:4] == [str(r), str(n_eta), "yes" if affine else "no"]
    assert "Kravaris" in " ".join(rows["van_de_vusse"])


def test_cli_example_without_a_name_is_bad_input(capsys):
    assert cli.main(["example"]) == cli.EXIT_INPUT
    assert "--list" in capsys.readouterr().err


def test_input_sign_changes_fails_assumption_2():
    spec = nd.load_example("input_sign_changes")
    result = spec.plant.check_input_sign(spec.sets.full)
    assert result.holds is False                        # ∂b/∂u = z1 + 0.1 on z1 ∈ [−0.5, 0.5]


# ---------------------------------------------------------------------------------------
# the normal form equals the original model
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(LITERATURE))
def test_normal_form_reproduces_the_original_model(name):
    orig, nf, out, to_nf = simulate_both(name)
    y_orig = orig.y[out]
    offset = LITERATURE[name][3][0][out]                # z1 = y - y*
    assert np.max(np.abs(y_orig - offset - nf.y[0])) < 1e-7 * (1 + np.max(np.abs(y_orig)))
    mapped = np.array([to_nf(orig.y[:, k]) for k in range(orig.y.shape[1])]).T
    assert np.max(np.abs(mapped - nf.y)) < 1e-6 * (1 + np.max(np.abs(mapped)))
    assert np.max(np.abs(nf.y[0])) > 1e-3               # the input moved the output


def lie_derivatives(model, out, n, r):
    x, u = ca.SX.sym("x", n), ca.SX.sym("u")
    f = ca.vertcat(*model([x[i] for i in range(n)], u, lib=ca))
    ys = [x[out]]
    for _ in range(r):
        ys.append(ca.jacobian(ys[-1], x) @ f)
    return x, u, ys


@pytest.mark.parametrize("name", sorted(LITERATURE))
def test_relative_degree_of_the_original_model(name):
    """y, ..., y^(r-1) do not depend on u; ∂y^(r)/∂u ≠ 0 at the operating point."""
    model, out, _, (x_star, u_star), *_ = LITERATURE[name]
    r = LIBRARY[name][0]
    x, u, ys = lie_derivatives(model, out, len(x_star), r)
    assert not any(ca.depends_on(y, u) for y in ys[:r])
    gain = float(ca.Function("g", [x, u], [ca.jacobian(ys[r], u)])(x_star, u_star))
    plant = normal_form(name)
    nf_gain = float(plant.db_du_function(np.zeros(plant.r), np.zeros(plant.n_eta), 0.0))
    assert abs(gain) > 1e-3 and gain == pytest.approx(nf_gain, rel=1e-12)


@pytest.mark.parametrize("name", sorted(LITERATURE))
def test_zeros_of_the_linearised_model(name):
    """python-control zeros of the linearised original = eig(F) of the normal form = closed form."""
    model, out, _, (x_star, u_star), *_ = LITERATURE[name]
    n = len(x_star)
    x, u = ca.SX.sym("x", n), ca.SX.sym("u")
    f = ca.vertcat(*model([x[i] for i in range(n)], u, lib=ca))
    jac = ca.Function("linearise", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u)])
    A, B = (np.array(m) for m in jac(x_star, u_star))
    assert np.allclose(np.array(ca.Function("f", [x, u], [f])(x_star, u_star)), 0.0, atol=1e-12)
    C = np.zeros((1, n))
    C[0, out] = 1.0
    zeros = np.sort_complex(ct.zeros(ct.ss(A, B, C, 0)))
    eig_F = np.sort_complex(np.linalg.eigvals(normal_form(name).F))
    assert np.allclose(zeros, eig_F, atol=1e-8)
    assert np.allclose(zeros, np.sort_complex(LIBRARY[name][3]), atol=1e-8)


def test_nonlinear_cart_pendulum_has_no_normal_form_1():
    """docs/plant-library.md: x, θ, π = lθ' + x' cos θ are u-free, and along the flow π' carries
    the term (sin θ cos θ / l) x'^2 at fixed (x, θ, π): any u-free η = φ(x, θ, π) with η'
    independent of x' must have φ_π = 0, so (x, η) cannot be coordinates."""
    l = CART["l"]
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")           # (x, θ, x', θ')
    f = ca.vertcat(*cart_pendulum_nonlinear([x[i] for i in range(4)], u, lib=ca))
    pi = l * x[3] + x[2] * ca.cos(x[1])
    rng = np.random.default_rng(0)
    u_gain = ca.Function("u_gain", [x, u], [ca.jacobian(ca.jacobian(ca.vertcat(x[0], x[1], pi), x) @ f, u)])
    for p in rng.uniform(-0.8, 0.8, size=(20, 5)):     # u-free: ∂φ'/∂u = 0 (u cancels in π')
        assert np.max(np.abs(np.array(u_gain(p[:4], p[4])))) < 1e-12
    # π' in the coordinates (x, θ, x', π): θ' = (π − x' cos θ)/l
    q = ca.SX.sym("q", 4)                               # (x, θ, x', π)
    theta_dot = (q[3] - q[2] * ca.cos(q[1])) / l
    pi_dot = ca.substitute(ca.jacobian(pi, x) @ f, ca.vertcat(x, u),
                           ca.vertcat(q[0], q[1], q[2], theta_dot, 0.0))
    d2 = ca.Function("d2", [q], [ca.jacobian(ca.jacobian(pi_dot, q[2]), q[2])])
    for p in rng.uniform(-0.8, 0.8, size=(20, 4)):
        assert float(d2(p)) == pytest.approx(2 * math.sin(p[1]) * math.cos(p[1]) / l, rel=1e-9)


# ---------------------------------------------------------------------------------------
# the main job on every library plant: design -> certificate -> verify, every law, export
# ---------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_main_job_runs_on_every_library_plant(name, tmp_path, capsys):
    """``nmpnn-design example NAME`` exits 0 (its fresh certificate re-verifies) whatever the
    verdicts, simulates every law (Fig. 2) and exports the controller."""
    assert cli.main(["example", name, "--out", str(tmp_path), "--tf", "1", "--basin-points", "2"]) == 0
    out = capsys.readouterr().out
    assert "re-verified, every claim confirmed" in out and "dopri5" in out  # the compiled stepper
    for suffix in ("_certificate.json", "_fig2.png", "_basins.json"):
        assert (tmp_path / f"{name}{suffix}").is_file()
    assert any((tmp_path / "controller").iterdir())
    # the summary starts with the certification, and the exported files state the same verdict (issue 28)
    cert = json.loads((tmp_path / f"{name}_certificate.json").read_text())
    failing = [c["key"] for c in cert["claims"] if by_key()[c["key"]].kind in ("hypothesis", "conclusion")
               and c["holds"] is not True]
    first = out.splitlines()[0]
    assert first.startswith("NOT CERTIFIED: " if failing else "CERTIFIED: ") and all(k in first for k in failing)
    exported = json.loads((tmp_path / "controller" / "interface.json").read_text())["certification"]
    assert exported["certified"] is (not failing) and [f["key"] for f in exported["failing"]] == failing
