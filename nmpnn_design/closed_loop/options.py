"""Options of a closed-loop simulation (:class:`SimulationOptions`: integrator, tolerances, divergence bound,
budgets) and the integrators and statuses they name (:mod:`nmpnn_design.closed_loop.simulate`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from ..core.errors import InputError
from ..core.jsonable import dataclass_to_dict
from ..core.validate import positive_integer, positive_number
from .stepper import PAIRS

__all__ = ["STATUSES", "INTEGRATORS", "DEFAULT_TOLERANCES", "FALLBACK_STEPS", "SimulationOptions"]


#: Values of :attr:`SimulationResult.status`.
STATUSES = ("ok", "diverged", "solver_error", "timeout")

#: The compiled stepper's CVODES fallback may take this many times ``max_num_steps`` on its interval.
FALLBACK_STEPS = 20

#: The compiled pair of ``integrator="auto"`` (the fastest at the basin grid's accuracy, docs/simulation.md).
DEFAULT_PAIR = "dopri5"

#: Default (rtol, atol) of the compiled pairs and of SUNDIALS (:meth:`SimulationOptions.tolerances`).
DEFAULT_TOLERANCES = {"compiled": (1e-8, 1e-10), "sundials": (1e-6, 1e-8)}

#: Values of :attr:`SimulationOptions.integrator`.
INTEGRATORS = ("auto",) + tuple(PAIRS) + ("cvodes", "idas")


@dataclass(frozen=True)
class SimulationOptions:
    """Integrator and run options (defaults suit the paper's example).

    Attributes
    ----------
    rtol, atol : float or None
        Relative / absolute tolerances of the integrator; None (default): those of
        :data:`DEFAULT_TOLERANCES` for it — 1e-8 / 1e-10 for the compiled pairs, 1e-6 / 1e-8
        for CVODES / IDAS (the accuracy each needs for the basin classification, see
        ``docs/simulation.md``).
    max_num_steps : int
        Maximum internal steps per sample interval Td (SUNDIALS ``mxstep``);
        exceeding it is a ``solver_error`` ("too much work").
    bound : float
        Divergence bound: the run stops with ``"diverged"`` as soon as the plant
        state, the controller state, the control u or the delay line exceeds it in
        absolute value at a sample, or a value is NaN/inf.
    wall_time : float or None
        Wall-clock budget in seconds of one call: a :meth:`Simulator.run`, or a whole batch of
        :meth:`Simulator.run_many` (the runs still going when it is exhausted stop with
        ``"timeout"``, each with its trajectory so far).  None: no wall-clock budget (the runs of a
        design's claims, which ``verify`` must re-derive on any machine; their work is bounded by the
        size estimate of :mod:`nmpnn_design.controller.limits` and ``max_num_steps`` per interval instead).
    chunk : int
        Sample intervals per ``mapaccum`` call of the fast path.
    method : str
        CVODES method: ``"adams"`` (default; Adams–Moulton with functional
        iteration, no Jacobian: fastest for the non-stiff loops of the paper,
        whose state is mostly the 300+ NN weights and filters) or ``"bdf"``
        (Newton with a sparse direct linear solver, for stiff plants).  IDAS
        (``implicit`` mode) always uses BDF.
    jit : bool
        Compile CVODES' / IDAS' right-hand side to C with CasADi's JIT when one of them is
        the integrator (needs a C compiler; seconds more construction, faster runs of
        those integrators; not cached).  Ignored with a compiled pair.
    store_controller_state : bool
        Keep the controller state trajectory xc(t_k) in the result.
    integrator : str
        ``"auto"`` (default): the compiled stepper :data:`DEFAULT_PAIR` in ``delayed`` mode when a C
        compiler is available (else CVODES, said once per process), IDAS in ``implicit``
        mode.  ``"rk43"``, ``"dopri5"``, ``"bs32"``: the compiled embedded Runge–Kutta pairs
        of :mod:`nmpnn_design.closed_loop.stepper` (``delayed`` mode; CVODES is their fallback on an
        interval they cannot integrate).  ``"cvodes"``: SUNDIALS CVODES (``delayed``).
        ``"idas"``: SUNDIALS IDAS (either mode; the only one for ``implicit``).
    threads : int or None
        Threads of a batched run (:meth:`Simulator.run_many`); None = the CPUs available.
    """

    rtol: Optional[float] = None
    atol: Optional[float] = None
    max_num_steps: int = 5000
    bound: float = 1e4
    wall_time: Optional[float] = 120.0
    chunk: int = 100
    method: str = "adams"
    jit: bool = False
    store_controller_state: bool = False
    integrator: str = "auto"
    threads: Optional[int] = None

    def __post_init__(self):
        for name in ("rtol", "atol", "bound", "wall_time"):
            if getattr(self, name) is not None or name == "bound":
                positive_number(getattr(self, name), name)
        for name in ("max_num_steps", "chunk"):
            positive_integer(getattr(self, name), name)
        if self.method not in ("bdf", "adams"):
            raise InputError(f"must be 'bdf' or 'adams', got {self.method!r}", "method")
        if self.integrator not in INTEGRATORS:
            raise InputError(f"must be one of {INTEGRATORS}, got {self.integrator!r}", "integrator")
        if self.threads is not None:
            positive_integer(self.threads, "threads")

    def tolerances(self, integrator: str) -> tuple:
        """(rtol, atol) used with an integrator: the options' own, else that integrator's defaults.

        Parameters
        ----------
        integrator : str
            A key of :data:`PAIRS`, ``"cvodes"`` or ``"idas"``.
        """
        rtol, atol = DEFAULT_TOLERANCES["compiled" if integrator in PAIRS else "sundials"]
        return (rtol if self.rtol is None else self.rtol), (atol if self.atol is None else self.atol)

    def to_dict(self) -> dict:
        """The options as plain JSON."""
        return dataclass_to_dict(self)
