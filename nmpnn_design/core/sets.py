"""Compact operating sets (boxes) of the paper: Ω_z, Ω_η and a u-range.

The paper's Assumption 2 asks for u ∈ R; no numeric or rigorous check can
cover an unbounded range, so every check here needs a finite box, and an
infinite or missing bound is reported as an :class:`~nmpnn_design.core.errors.InputError`
naming the variable (erratum 5 in ``docs/errata.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable, Mapping, Sequence

import numpy as np

from .errors import InputError

if TYPE_CHECKING:
    from .types import ArrayLike

__all__ = ["Box"]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``{x : lower <= x <= upper}`` with named axes.

    Parameters
    ----------
    names : tuple of str
        One name per axis (``("z1", "z2", "eta", "u")``).
    lower, upper : ndarray
        Finite bounds, ``lower <= upper`` component-wise.
    """

    names: tuple
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        names = tuple(self.names)
        if len(set(names)) != len(names):
            raise InputError(f"axis names must be unique, got {names}", "names")
        for name in names:
            if not isinstance(name, str) or not name:
                raise InputError(f"axis names must be non-empty strings, got {name!r}", "names")
        lower = _as_bound_vector(self.lower, len(names), "lower")
        upper = _as_bound_vector(self.upper, len(names), "upper")
        for name, lo, hi in zip(names, lower, upper):
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise InputError(
                    f"the range of {name} must be finite, got [{lo}, {hi}]: a compact set is "
                    "needed for any check (the paper's u ∈ R cannot be checked)", name)
            if lo > hi:
                raise InputError(f"lower bound {lo} exceeds upper bound {hi}", name)
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @classmethod
    def from_ranges(cls, ranges: Mapping[str, Sequence[float]]) -> "Box":
        """Build a box from ``{"z1": (-1, 1), "u": (-5, 5)}`` (insertion order kept)."""
        names, lower, upper = [], [], []
        for name, rng in ranges.items():
            try:
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError):
                raise InputError(f"a range must be two numbers [lower, upper], got {rng!r}",
                                 str(name)) from None
            names.append(str(name))
            lower.append(lo)
            upper.append(hi)
        return cls(tuple(names), np.array(lower), np.array(upper))

    @property
    def dim(self) -> int:
        """Number of axes."""
        return len(self.names)

    @property
    def center(self) -> np.ndarray:
        """The midpoint of every axis."""
        return 0.5 * (self.lower + self.upper)

    @property
    def widths(self) -> np.ndarray:
        """upper − lower of every axis."""
        return self.upper - self.lower

    def range_of(self, name: str) -> tuple:
        """``(lower, upper)`` of one named axis.

        Parameters
        ----------
        name : str
            The axis (``"z1"``, ``"eta"``, ``"u"``).
        """
        i = self.index(name)
        return float(self.lower[i]), float(self.upper[i])

    def index(self, name: str) -> int:
        """The position of an axis; raises :class:`~nmpnn_design.core.errors.InputError` for an unknown one.

        Parameters
        ----------
        name : str
            The axis.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"box has no axis {name!r}; axes are {self.names}", name) from None

    def contains(self, points: ArrayLike) -> np.ndarray:
        """Boolean mask of the points inside the box (bounds included).

        Parameters
        ----------
        points : array_like, shape (N, dim) or (dim,)
            Points in axis order.
        """
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return np.all((p >= self.lower) & (p <= self.upper), axis=1)

    def select(self, names: Iterable[str]) -> "Box":
        """The box restricted to (and reordered as) ``names``.

        Parameters
        ----------
        names : iterable of str
            Axes of this box.
        """
        idx = [self.index(n) for n in names]
        return Box(tuple(self.names[i] for i in idx), self.lower[idx], self.upper[idx])

    def product(self, other: "Box") -> "Box":
        """Cartesian product ``self × other`` (axis names must not clash).

        Parameters
        ----------
        other : Box
            The box whose axes follow this one's.
        """
        return Box(self.names + other.names, np.concatenate([self.lower, other.lower]),
                   np.concatenate([self.upper, other.upper]))

    def corners(self) -> np.ndarray:
        """All 2**dim vertices, shape (2**dim, dim)."""
        grids = np.meshgrid(*[[lo, hi] for lo, hi in zip(self.lower, self.upper)], indexing="ij")
        return np.stack([g.ravel() for g in grids], axis=1)

    def grid(self, points_per_axis: int) -> np.ndarray:
        """A tensor grid with ``points_per_axis`` points per axis, plus, on every
        axis whose range contains 0, the value 0 itself (so that special points
        like z1 = 0 are never missed by a sampled check).

        Parameters
        ----------
        points_per_axis : int
            Points per axis (at least 2), shape of the result (about ``points_per_axis**dim``, dim).
        """
        axes = []
        for lo, hi in zip(self.lower, self.upper):
            vals = np.linspace(lo, hi, max(int(points_per_axis), 2))
            if lo <= 0.0 <= hi:
                vals = np.unique(np.append(vals, 0.0))
            axes.append(vals)
        grids = np.meshgrid(*axes, indexing="ij")
        return np.stack([g.ravel() for g in grids], axis=1)

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """``n`` uniform random points, shape (n, dim).

        Parameters
        ----------
        n : int
            How many.
        rng : numpy.random.Generator or int, optional
            The generator, or its seed (reproducible); default: a fresh one.
        """
        rng = np.random.default_rng(rng)
        return self.lower + rng.random((int(n), self.dim)) * self.widths

    def to_dict(self) -> dict:
        """``{axis name: [lower, upper]}`` (plain JSON)."""
        return {name: [float(lo), float(hi)] for name, lo, hi in zip(self.names, self.lower, self.upper)}


def _as_bound_vector(values, n: int, what: str) -> np.ndarray:
    try:
        arr = np.array(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"bounds must be numbers, got {values!r}", what) from None
    if arr.shape != (n,):
        raise InputError(f"expected {n} bounds, got {arr.size}", what)
    if np.any(np.isnan(arr)):
        raise InputError(f"bounds must not be NaN, got {arr}", what)
    return arr
