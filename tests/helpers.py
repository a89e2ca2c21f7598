"""Shared test helpers: cached designs of the built-in examples, and small plants and controllers
used by several test modules (no test module imports another)."""

from __future__ import annotations

import copy
import functools

import nmpnn_design as nd


@functools.lru_cache(maxsize=None)
def spec(name: str):
    """The parsed built-in example ``name`` (cached: specs are immutable)."""
    return nd.load_example(name)


@functools.lru_cache(maxsize=None)
def design(name: str) -> nd.Design:
    """One :class:`Design` per built-in example for the whole session."""
    return nd.Design(spec(name))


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


#: Plants beyond the built-in examples on which every claim is computed and verified.
EXTRA_PLANTS = {
    # two internal states, F = [[0.5, 1], [0, -1]], g = [0, 1]; k by LQR
    "two_internal_states": variant(
        "paper_repaired", **{"plant.b": "z2 + eta1 + u - exp(-z1^2*u)",
                             "plant.f_eta": ["0.5*eta1 + eta2 + 0.1*eta1^2", "-eta2 + z1"],
                             "sets.eta": None, "sets.eta1": [-0.25, 0.25], "sets.eta2": [-0.25, 0.25],
                             "internal.k": "lqr", "simulation.x0": {"z1": 0.2, "z2": 0.0, "eta1": 0.1,
                                                                    "eta2": 0.0}}),
    # affine in u with db/du = z1 + 0.1 changing sign on the box (Assumption 2 fails)
    "input_sign_changes": variant("paper_repaired", **{"plant.b": "z2 + eta + z1*u + 0.1*u"}),
}


@functools.lru_cache(maxsize=None)
def extra_design(name: str) -> nd.Design:
    """One :class:`Design` per plant of :data:`EXTRA_PLANTS`."""
    return nd.Design(nd.load_spec(EXTRA_PLANTS[name]))
