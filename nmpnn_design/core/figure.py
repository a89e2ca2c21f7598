"""The result of every plotting function of the toolbox: a :class:`Plot` (figure, panels, artists by role, notes).

One small module so that the analyses that draw (:mod:`~nmpnn_design.error_dynamics.spr`, :mod:`~nmpnn_design.error_dynamics.passivity`,
:mod:`~nmpnn_design.model.contraction`, :mod:`~nmpnn_design.closed_loop.plots`) return the same thing without importing each other.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from typing import IO, TYPE_CHECKING, Union

from matplotlib.figure import Figure

from .files import atomic_path

if TYPE_CHECKING:
    from .types import PathLike

__all__ = ["Plot"]


@dataclass(frozen=True, eq=False)
class Plot:
    """A drawn figure.

    Attributes
    ----------
    figure : Figure
        The root figure (also when drawn into a subfigure or given axes).
    axes : tuple of Axes
        The panels, in reading order.
    artists : dict
        Role -> tuple of artists (``"lines"``, ``"stops"``, ``"points"``, ``"legends"``, ...).
    notes : tuple of str
        What the figure states besides the data, e.g. which panels clip the y-axis.
    """

    figure: Figure
    axes: tuple
    artists: dict = field(default_factory=dict)
    notes: tuple = ()

    def savefig(self, fname: Union[PathLike, IO], **kwargs) -> None:
        """``figure.savefig``; a path is written atomically (:func:`nmpnn_design.core.files.atomic_path`), a file
        object as given.

        Parameters
        ----------
        fname : str, Path or file object
            Where to save (the extension chooses the format).
        """
        if not isinstance(fname, (str, os.PathLike)):
            return self.figure.savefig(fname, **kwargs)
        with atomic_path(fname) as tmp:
            return self.figure.savefig(tmp, **kwargs)

    def _repr_png_(self) -> bytes:
        buf = io.BytesIO()
        self.figure.savefig(buf, format="png", dpi=90)
        return buf.getvalue()
