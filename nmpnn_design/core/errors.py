"""The package's exception hierarchy.

Every error raised at the public API boundary is a subclass of
:class:`NmpnnError`, carries the name of the offending parameter where there
is one, and is raised *before* any solver runs.  A verdict that is "false"
(SPR fails, an assumption does not hold on a box, a simulation diverges) is a
result object, never one of these exceptions.
"""

from __future__ import annotations

__all__ = ["NmpnnError", "InputError", "SpecError", "ModelValidityError", "AssumptionError",
           "SolverError", "SimulationError", "CertificateError"]


class NmpnnError(Exception):
    """Root of all errors raised by nmpnn_design.

    Parameters
    ----------
    message : str
        Human readable explanation.
    parameter : str, optional
        Name of the offending parameter (``"F"``, ``"sets.u"``, ``"b"``...).
    """

    def __init__(self, message: str, parameter: str | None = None):
        self.parameter = parameter
        self.message = message
        text = f"{parameter}: {message}" if parameter else message
        super().__init__(text)


class InputError(NmpnnError, ValueError):
    """Bad input to a public function: wrong shape, NaN/inf, wrong type,
    improper transfer function, unbounded set, unknown option..."""


class SpecError(InputError):
    """A spec file or an expression string is malformed.

    Parameters
    ----------
    message : str
        What is wrong.
    parameter : str, optional
        Dotted key of the spec entry (``"plant.b"``).
    text : str, optional
        The expression string, when the error is inside one.
    position : int, optional
        0-based character offset inside ``text``.
    """

    def __init__(self, message: str, parameter: str | None = None,
                 text: str | None = None, position: int | None = None):
        self.text = text
        self.position = position
        if text is not None and position is not None:
            message = (f"{message} at position {position}\n"
                       f"    {text}\n    {' ' * position}^")
        super().__init__(message, parameter)
        self.message = message


class ModelValidityError(SpecError):
    """A model expression of a spec, or one of its first derivatives, is not finite somewhere
    on the operating set (:mod:`nmpnn_design.model.validity`).

    Parameters
    ----------
    message : str
        Human readable explanation.
    parameter : str, optional
        The expression key (``"plant.b"``).
    result : ModelValidity, optional
        The check, with the witness point.
    """

    def __init__(self, message: str, parameter: str | None = None, result: object = None):
        self.result = result
        super().__init__(message, parameter)


class AssumptionError(NmpnnError):
    """A structural hypothesis that the construction itself needs does not
    hold (e.g. (F, g) not stabilizable, Assumption 1).

    Parameters
    ----------
    message : str
        Human readable explanation.
    parameter : str, optional
        The spec entry to change (``"internal.k"``, ``"plant.delta_eta"``).
    result : Verdict, optional
        The check that failed, with its numbers and witness.
    """

    def __init__(self, message: str, parameter: str | None = None, result: object = None):
        self.result = result
        super().__init__(message, parameter)


class SolverError(NmpnnError):
    """A numerical solver could not be run or returned something unusable
    (not a verdict: an infeasible LMI is reported as a result)."""


class SimulationError(NmpnnError):
    """A simulation could not be set up (a failing *run* is a result)."""


class CertificateError(NmpnnError):
    """A certificate file is unreadable or of an unknown schema version."""
