"""Type aliases of the public API's annotations (imported for type checking only: every module of the package has
``from __future__ import annotations``, so an annotation costs nothing at run time)."""

from __future__ import annotations

import os
from typing import Any, Mapping, Sequence, Union

from numpy.typing import ArrayLike

__all__ = ["ArrayLike", "PathLike", "Coefficients", "StateValues", "Matrix"]

#: A file path.
PathLike = Union[str, os.PathLike]
#: Polynomial coefficients, highest power first (ints, Fractions, floats read exactly), or a transfer-function or
#: state-space object (python-control's, :class:`~nmpnn_design.error_dynamics.transfer.RationalTF`).
Coefficients = Union[Sequence[Any], Any]
#: A plant state by state name, or as a vector in the plant's state order.
StateValues = Union[Mapping[str, float], ArrayLike]
#: A real matrix (rows of numbers or an array).
Matrix = Union[Sequence[Sequence[float]], ArrayLike]
