"""Shared test helpers: cached designs of the built-in examples, and small plants and controllers
used by several test modules (no test module imports another)."""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from hypothesis import strategies as st

import nmpnn_design as nd
from nmpnn_design.expressions import FUNCTIONS
from nmpnn_design.plant import NormalFormPlant, NormalFormSymbols


@functools.lru_cache(maxsize=None)
def example_spec(name: str):
    """The parsed built-in example ``name`` (cached: specs are immutable; copy ``.raw`` before
    changing it)."""
    return nd.load_example(name)


@functools.lru_cache(maxsize=None)
def design(name: str) -> nd.Design:
    """One :class:`Design` per built-in example for the whole session."""
    return nd.Design(example_spec(name))


def certificate(name: str) -> dict:
    """A fresh copy of the certificate of ``design(name)`` (safe to mutate)."""
    return copy.deepcopy(design(name).certificate())


def variant(name: str, **changes) -> dict:
    """The raw spec of a built-in example with ``{"section.key": value}`` changes (None removes
    the key): a new plant for the tests, e.g. ``variant("paper_repaired", **{"plant.b": "z1*u"})``."""
    import tomllib

    from nmpnn_design.examples import example_path

    raw = tomllib.loads(example_path(name).read_text(encoding="utf-8"))
    for dotted, value in changes.items():
        section, key = dotted.split(".")
        if value is None:
            del raw[section][key]
        else:
            raw[section][key] = value
    return raw


# ---------------------------------------------------------------------------------------
# a linear plant and a stand-in controller with the attributes of docs/controller-interface.md
# (test_simulate, test_basins, test_verdict)
# ---------------------------------------------------------------------------------------
SIGNALS = ("e", "e_tilde", "y_d", "v", "u_L", "u_ad", "u_R", "norm_w", "norm_V", "phi")
LAW_VECTORS = {"L": (0.0, 0.0), "L+ad": (1.0, 0.0), "L+ad-R": (1.0, 1.0)}


@dataclass(frozen=True)
class StandInController:
    function: ca.Function
    xc0: np.ndarray
    mode: str
    Td: float
    n1: int
    r: int
    n_y_taps: int
    n_u_taps: int
    signal_names: tuple = SIGNALS
    state_layout: dict = field(default_factory=lambda: {"q": slice(0, 1)})

    def law_vector(self, name):
        return np.array(LAW_VECTORS[name])


@dataclass(frozen=True)
class LinearGains:
    """u_L = −(k_y y + k_q q + k_eta η), u_ad = c·taps + kappa·u(t), u_R = rho·y,
    q̇ = y − lam·q; u = u_L + a_ad u_ad − a_R u_R."""

    k_y: float = 9.0
    k_q: float = -0.2
    k_eta: float = 14.0
    lam: float = 0.5
    c: tuple = (0.3, -0.2, 0.1, -0.15, 0.05)  # tap gains; the first n_taps are used
    kappa: float = 0.25
    rho: float = 0.4


def linear_controller(mode="delayed", Td=0.01, n1=3, r=2, gains=LinearGains(), xc_dot=None):
    ny, nu = n1 - 1, n1 - r
    xc, y, eta = ca.SX.sym("xc", 1), ca.SX.sym("y"), ca.SX.sym("eta", 1)
    taps, u_now, law = ca.SX.sym("taps", ny + nu), ca.SX.sym("u_now"), ca.SX.sym("law", 2)
    u_t = u_now if mode == "implicit" else taps[ny]
    u_L = -(gains.k_y * y + gains.k_q * xc[0] + gains.k_eta * eta[0])
    u_ad = sum(gains.c[i] * taps[i] for i in range(ny + nu)) + gains.kappa * u_t
    u_R = gains.rho * y
    u = u_L + law[0] * u_ad - law[1] * u_R
    qdot = y - gains.lam * xc[0] if xc_dot is None else xc_dot(xc, y, eta)
    sig = ca.vertcat(-y, -y, 0, u, u_L, u_ad, u_R, ca.fabs(xc[0]), 0, 0)
    fn = ca.Function("controller", [xc, y, eta, taps, u_now, law], [ca.vertcat(qdot), u, sig],
                     ["xc", "y", "eta", "taps", "u_now", "law"], ["xc_dot", "u", "signals"])
    return StandInController(fn, np.zeros(1), mode, Td, n1, r, ny, nu)


PLANT = dict(a0=-1.0, a1=-3.0, c=0.4, F=0.8, g=1.0)


def linear_plant(**kw):
    p = dict(PLANT, **kw)
    s = NormalFormSymbols(2, 1)
    b = p["a0"] * s.z[0] + p["a1"] * s.z[1] + p["c"] * s.eta[0] + s.u
    return NormalFormPlant.from_linear_part(s, b, [[p["F"]]], [p["g"]], [0.0])


# ---------------------------------------------------------------------------------------
# expression strings from the parser grammar (test_interval, test_prover)
# ---------------------------------------------------------------------------------------
_numbers = st.one_of(
    st.integers(0, 9).map(str),
    st.floats(0.01, 20.0, allow_nan=False).map(lambda v: f"{v:.3g}"),
    st.just("pi"),
)
_leaves = st.one_of(st.sampled_from(["x", "y", "z"]), _numbers)
_exponents = st.sampled_from(["2", "3", "4", "-1", "-2", "0.5", "1.5", "-0.5", "y", "(x)", "0"])


def _extend(children):
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/"]), children)
        .map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(children, st.sampled_from(["^", "**"]), _exponents)
        .map(lambda t: f"({t[0]}){t[1]}{t[2]}"),
        children.map(lambda s: f"-{s}"),
        st.tuples(st.sampled_from(sorted(FUNCTIONS)), children).map(lambda t: f"{t[0]}({t[1]})"),
    )


#: Random expression strings in the variables x, y, z (hypothesis strategy).
EXPRESSIONS = st.recursive(_leaves, _extend, max_leaves=7)
