"""Built-in examples shipped with the package (usable after ``pip install``).

``paper``
    Section 6 of the paper, non-affine reading b = z2 + η + u − exp(−z1² u)
    (default; erratum 1 in ``docs/errata.md``).
``paper_affine``
    Section 6 exactly as printed, b = z2 + η + u − exp(−z1²) u.
``paper_repaired``
    The non-affine reading with the changes every failing check asks for (k_c, a
    leaky integrator in D_L, a box on which (23) holds, a smaller γ_φ); see the file.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import InputError

__all__ = ["EXAMPLES", "example_path", "load_example", "resolve_spec"]

EXAMPLES = ("paper", "paper_affine", "paper_repaired")


def example_path(name: str) -> Path:
    """Path of the TOML file of a built-in example."""
    if name not in EXAMPLES:
        raise InputError(f"unknown example {name!r}; available: {', '.join(EXAMPLES)}", "name")
    return Path(str(resources.files(__package__).joinpath(f"{name}.toml")))


def load_example(name: str = "paper"):
    """The parsed :class:`~nmpnn_design.spec.DesignSpec` of a built-in example."""
    from ..spec import load_spec

    return load_spec(example_path(name))


def resolve_spec(name_or_path: str):
    """A spec from a file path, or from a built-in example name (``"paper"``).

    Used by the CLI so that ``nmpnn-design spr paper`` works without a file.
    """
    from ..spec import load_spec

    if name_or_path in EXAMPLES and not Path(name_or_path).exists():
        return load_example(name_or_path)
    return load_spec(Path(name_or_path))
