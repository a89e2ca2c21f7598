"""Built-in examples shipped with the package (usable after ``pip install``).

The list is the set of TOML files in this directory (:data:`EXAMPLES`); each file's
``description`` is its one-line summary and names its source (:func:`example_summaries`,
``nmpnn-design example --list``).  The plants, their sources and normal-form derivations are in
``docs/plant-library.md``.

The paper's example, three readings:

``paper``
    Section 6 of the paper, non-affine reading b = z2 + η + u − exp(−z1² u)
    (default; erratum 1 in ``docs/errata.md``).
``paper_affine``
    Section 6 exactly as printed, b = z2 + η + u − exp(−z1²) u.
``paper_repaired``
    The non-affine reading with the changes every failing check asks for (k_c, a
    leaky integrator in D_L, a box on which (23) holds, a smaller γ_φ); see the file.

The plant library (r = relative degree, dim η = number of internal states):

``van_de_vusse``
    Isothermal van de Vusse CSTR, output C_B (r = 1, dim η = 1, affine).
``boost_converter``
    DC–DC boost converter, output voltage (r = 1, dim η = 1, affine).
``cart_pendulum_linear``
    Cart–pendulum linearised about upright, output cart position (r = 2, dim η = 2, affine).
``pvtol_lateral``
    PVTOL lateral dynamics at hover (r = 2, dim η = 2, affine).
``flexible_joint_inverted``
    Flexible-joint arm about upright, output motor angle (r = 2, dim η = 2, affine, nonlinear).
``two_internal_states``, ``three_internal_states``
    Synthetic, r = 2, non-affine, with two and three internal states.
``relative_degree_3``, ``relative_degree_4``
    Synthetic, one internal state; affine (r = 3) and non-affine (r = 4).
``input_sign_changes``
    A negative example: ∂b/∂u changes sign on the box (Assumption 2 fails).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca

from ...core.errors import InputError

if TYPE_CHECKING:
    from ..spec import DesignSpec

__all__ = ["EXAMPLES", "ExampleSummary", "example_path", "example_summaries", "load_example",
           "resolve_spec"]

_PAPER = ("paper", "paper_affine", "paper_repaired")

#: Names of the built-in examples: the paper's three readings first, then the plant library
#: in alphabetical order (one name per TOML file of this package).
EXAMPLES = _PAPER + tuple(sorted(
    Path(entry.name).stem for entry in resources.files(__package__).iterdir()
    if entry.name.endswith(".toml") and Path(entry.name).stem not in _PAPER))


@dataclass(frozen=True)
class ExampleSummary:
    """One line of ``nmpnn-design example --list``.

    Attributes
    ----------
    name : str
    r : int
        Relative degree, eq. (1).
    n_eta : int
        Number of internal states η.
    affine : bool
        True when ∂b/∂u does not depend on u (∂²b/∂u² ≡ 0 symbolically).
    description : str
        The spec's one-line description, with its source.
    """

    name: str
    r: int
    n_eta: int
    affine: bool
    description: str


def example_path(name: str) -> Path:
    """Path of the TOML file of a built-in example."""
    if name not in EXAMPLES:
        raise InputError(f"unknown example {name!r}; available: {', '.join(EXAMPLES)}", "name")
    return Path(str(resources.files(__package__).joinpath(f"{name}.toml")))


def load_example(name: str = "paper") -> DesignSpec:
    """The parsed :class:`~nmpnn_design.model.spec.DesignSpec` of a built-in example.

    Parameters
    ----------
    name : str
        One of :data:`EXAMPLES` (the paper's three readings and the plant library).
    """
    from ..spec import load_spec

    return load_spec(example_path(name))


def example_summaries() -> tuple:
    """An :class:`ExampleSummary` for every name of :data:`EXAMPLES`, in that order."""
    summaries = []
    for name in EXAMPLES:
        spec = load_example(name)
        plant = spec.plant
        summaries.append(ExampleSummary(name=name, r=plant.r, n_eta=plant.n_eta,
                                        affine=not ca.depends_on(plant.db_du, plant.u),
                                        description=spec.description))
    return tuple(summaries)


def resolve_spec(name_or_path: str):
    """A spec from a file path, or from a built-in example name (``"paper"``).

    Used by the CLI so that ``nmpnn-design spr paper`` works without a file.
    """
    from ..spec import load_spec

    if name_or_path in EXAMPLES and not Path(name_or_path).exists():
        return load_example(name_or_path)
    path = Path(name_or_path)
    if not path.exists() and path.suffix == "" and len(path.parts) == 1:     # meant as an example name
        raise InputError(f"{name_or_path!r} is neither a built-in example ({', '.join(EXAMPLES)}) nor a spec file",
                         "spec")
    return load_spec(path)
