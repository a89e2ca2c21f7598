"""Closed-loop simulation: plant (1) + the controller Function, with SUNDIALS through CasADi.

The closed loop is the true plant, eq. (1) (``plant.dynamics_function(x, u) ->
(xdot, y)``, with the true b and Δη), in feedback with the controller Function
of ``docs/controller-interface.md``::

    controller(xc, y, eta, taps, u_now, law) -> (xc_dot, u, signals)

Tapped delay line (eq. 35, docs/architecture.md, Semantics)
-------------------------------------
The line is sampled at t_k = k·Td.  On [t_k, t_{k+1}) the taps are held::

    taps_k = [y(t_{k-1}), ..., y(t_{k-n1+1}), u(t_k^-), ..., u(t_{k-(n1-r-1)}^-)]

and at t_{k+1} they are shifted: y taps <- [y(t_k), y taps[:-1]], u taps <-
[u(t_{k+1}^-), u taps[:-1]], where u(t_{k+1}^-) is the control at the end of
interval k (left limit).  Before t = 0 the history is y(0) and u = 0.

Feedthrough modes (the algebraic loop of eq. 20)
-------------------------------------------------
``delayed``
    The controller is explicit (u(t) inside ζ is the first u tap); one CVODES
    integrator over [0, Td] with parameters (taps, law).
``implicit``
    u is an algebraic variable of a semi-explicit DAE, ``0 = u − controller(..,
    u_now=u, ..).u``, integrated by IDAS.  At each t_k the consistent u is found
    first with a Newton rootfinder (initial guess u(t_k^-)) and passed as z0.  The
    contraction factor |∂u/∂u_now| of the fixed-point map (Assumption 3, eq. 21)
    is recorded at every sample; a value ≥ 1 ends the run as a ``solver_error``
    (loss of contraction).

Speed and failures
------------------
One integrator over one sample interval is built once.  A step Function (interval
integration + tap shift + the samples to record) is chained with ``mapaccum``
over chunks of the horizon, so each chunk is one CasADi call.  Inside the step a
``Function.conditional`` freezes the state once it leaves the divergence bound
(or is NaN), so a diverging chunk costs almost nothing more.  When a chunk raises
(e.g. CVODES ``CV_TOO_MUCH_WORK``), it is re-run step by step from its start to
keep the trajectory up to the failing interval.  Failures are results
(:class:`SimulationResult` with ``status`` ``"diverged"``, ``"solver_error"`` or
``"timeout"``), never exceptions; bad *input* raises
:class:`~nmpnn_design.core.errors.InputError`.
"""

from __future__ import annotations

import contextlib
import glob
import io
import math
import os
import re
import sys
import tempfile
import threading
import time
import warnings
from dataclasses import replace
from typing import TYPE_CHECKING, NamedTuple, Optional, Sequence, Union

import casadi as ca
import numpy as np

from ..core.errors import InputError, SimulationError
from ..core.progress import Progress, Reporter
from ..model.spec import LAWS
from .loop import ClosedLoop
from .options import DEFAULT_PAIR, FALLBACK_STEPS, SimulationOptions
from .result import SimulationResult
from .stepper import PAIRS, STATUS, compiled_stepper

if TYPE_CHECKING:
    from ..controller.build import Controller
    from ..core.types import ArrayLike, StateValues
    from ..model.plant import NormalFormPlant
    from .stepper import CompiledStepper

__all__ = ["Simulator", "simulate_laws"]


# ---------------------------------------------------------------------------------------
# simulator
# ---------------------------------------------------------------------------------------
class Simulator:
    """Closed loop of a plant and a controller Function, integrators built once.

    Parameters
    ----------
    plant : NormalFormPlant or None
        The true plant of eq. (1) (uses ``dynamics_function``, ``state_names``,
        ``r``, ``n_eta``).  Omit when ``closed_loop`` is given.
    controller : Controller
        Anything with the attributes of ``docs/controller-interface.md``.
    options : SimulationOptions, optional
    closed_loop : ClosedLoop, optional
        Prepackaged closed loop (used when rebuilding in worker processes).
    stepper : CompiledStepper, optional
        A compiled stepper already loaded for this closed loop (a Design lends its own); default: found in the
        private cache or compiled (:mod:`nmpnn_design.closed_loop.stepper`), CVODES when no compiler is found.

    Notes
    -----
    Construction (integrator, rootfinder, step and chunk Functions) is the
    expensive part; :meth:`run` then reuses them for any initial state, law and
    horizon.  A Simulator pickles by its :class:`ClosedLoop` and options and is
    rebuilt on unpickling.
    """

    def __init__(self, plant: Optional[NormalFormPlant] = None, controller: Optional[Controller] = None,
                 options: Optional[SimulationOptions] = None, *, closed_loop: Optional[ClosedLoop] = None,
                 stepper: Optional[CompiledStepper] = None):
        if closed_loop is None:
            if plant is None or controller is None:
                raise InputError("give plant and controller, or closed_loop", "controller")
            closed_loop = ClosedLoop.from_parts(plant, controller)
        if options is None:
            options = SimulationOptions()
        if not isinstance(options, SimulationOptions):
            raise InputError("must be a SimulationOptions", "options")
        self.closed_loop = closed_loop
        self.options = options
        t0 = time.perf_counter()
        #: What integrates the runs (:attr:`SimulationResult.integrator`).
        self.integrator = self._integrator_name()
        #: Tolerances used (those of the integrator asked for, also when CVODES stands in for it).
        self.rtol, self.atol = options.tolerances(self.integrator)
        self._build()
        self._stepper = None
        if self.integrator in PAIRS:
            self._stepper = stepper if stepper is not None else self._compile()
            if self._stepper is None:
                self.integrator = "cvodes"
        self._chunks = {}
        self._chunk(options.chunk)  # the fast-path Function, built now rather than at the first run
        #: Seconds spent building the integrator, the step and the chunk Functions.
        self.construction_time = time.perf_counter() - t0

    def __reduce__(self):
        return (_rebuild_simulator, (self.closed_loop, self.options, self._stepper))

    @property
    def stepper(self):
        """The :class:`~nmpnn_design.closed_loop.stepper.CompiledStepper` used, or None (CVODES / IDAS)."""
        return self._stepper

    @property
    def mode(self) -> str:
        """The feedthrough mode of the closed loop (``"delayed"`` or ``"implicit"``)."""
        return self.closed_loop.mode

    @property
    def interval_function(self) -> ca.Function:
        """The one-period map of the sampled-data loop, ``advance(S, law) -> (S_next, record)``
        on S = [x; xc; taps] (what every run chains; :mod:`nmpnn_design.closed_loop.local_stability`
        linearises it)."""
        return self._interval

    # -- construction ------------------------------------------------------------------
    def _build(self):
        """Build the closed loop's CasADi Functions: the controller outputs ``_ctrl``, the interval
        integrator of the mode (and its rootfinder or the compiled stepper's Functions) and the
        one-interval Functions ``_record``, ``_interval`` and ``_step``."""
        loop = self._loop_symbols()
        jit, jit_name = self._jit_options()
        # controller outputs at a given (X, taps, u_now, law) for recording
        self._ctrl = ca.Function("ctrl", [loop.X, loop.taps, loop.u_alg, loop.law],
                                 [loop.u_ctrl, _cse(loop.signals), ca.jacobian(loop.u_ctrl, loop.u_alg)],
                                 jit if loop.use_sx else {})
        common = {"abstol": self.atol, "reltol": self.rtol, "max_num_steps": int(self.options.max_num_steps),
                  "disable_internal_warnings": True, **jit}
        if self.closed_loop.mode == "delayed":
            self._build_delayed(loop, common)
        else:
            self._build_implicit(loop, common)
        if jit_name:  # CasADi 3.7 also leaves a copy of the generated source in the cwd
            for leftover in glob.glob(os.path.join(os.getcwd(), glob.escape(jit_name) + "*.c")):
                with contextlib.suppress(OSError):
                    os.remove(leftover)
        self._build_interval()

    def _loop_symbols(self) -> "_LoopSymbols":
        """The symbols of the held-tap loop (SX when plant and controller are SXFunctions) and the
        controller's outputs on them."""
        cl = self.closed_loop
        use_sx = cl.controller_function.is_a("SXFunction") and cl.plant_function.is_a("SXFunction")
        Sym = ca.SX if use_sx else ca.MX
        nx, nxc, nt = cl.n_x, cl.n_xc, cl.n_taps
        X = Sym.sym("X", nx + nxc)
        taps = Sym.sym("taps", nt)
        law = Sym.sym("law", 2)
        u_alg = Sym.sym("u")
        x, xc = X[:nx], X[nx:]
        y = cl.plant_function(x, 0)[1]  # y = z1 does not depend on u
        eta = x[cl.r:]
        u_prev = taps[cl.n_y_taps]  # u(t_k^-), the first u tap
        u_now = u_alg if cl.mode == "implicit" else u_prev
        xc_dot, u_ctrl, signals = cl.controller_function(xc, y, eta, taps, u_now, law)
        return _LoopSymbols(use_sx=use_sx, X=X, taps=taps, law=law, u_alg=u_alg, x=x, xc_dot=xc_dot,
                            u_ctrl=u_ctrl, signals=signals, p=ca.vertcat(taps, law))

    def _jit_options(self) -> tuple:
        """``(options, name)`` of CasADi's JIT when the options ask for it and the loop is not
        integrated by a compiled pair (whose CVODES fallback is interpreted); ``({}, None)`` else."""
        if not (self.options.jit and self.integrator not in PAIRS):
            return {}, None
        # generated C and shared objects go to the temp dir, not the working dir
        jit_dir = os.path.join(tempfile.gettempdir(), "nmpnn_design_jit")
        os.makedirs(jit_dir, exist_ok=True)
        jit_name = f"nmpnn_closed_loop_{os.getpid()}_{id(self):x}_"
        return dict(jit=True, compiler="shell", jit_name=jit_name,
                    jit_options={"flags": ["-O2"], "directory": jit_dir}), jit_name

    def _build_delayed(self, loop: "_LoopSymbols", common: dict):
        """Delayed mode: the ODE integrator (CVODES, or IDAS when asked for), the parts of the
        CVODES fallback and the compiled stepper's two Functions."""
        cl, opt = self.closed_loop, self.options
        X, taps, law = loop.X, loop.taps, loop.law
        xdot = cl.plant_function(loop.x, loop.u_ctrl)[0]
        ode = _cse(self._guard(ca.vertcat(xdot, loop.xc_dot), X))
        dae = {"x": X, "p": loop.p, "ode": ode}
        if self.integrator == "idas":
            self._integrator = ca.integrator("interval", "idas", dae, 0.0, cl.Td, common)
        else:
            cv = dict(common)
            if opt.method == "adams":
                cv.update(linear_multistep_method="adams", nonlinear_solver_iteration="functional")
            self._integrator = ca.integrator("interval", "cvodes", dae, 0.0, cl.Td, cv)
        self._rootfinder = None
        self._fallback_parts, self._fallback = (dae, common), None
        # the compiled stepper's two Functions (delayed mode: ∂u/∂u_now ≡ 0); dense outputs (generated
        # C writes structural nonzeros only); the guard is applied in C (a third of the instructions)
        raw = ca.densify(_cse(ca.vertcat(xdot, loop.xc_dot)))
        self._stepper_functions = (
            ca.Function("nmpnn_rhs", [X, taps, law], [raw, ca.densify(loop.u_ctrl)]),
            ca.Function("nmpnn_record", [X, taps, law], [ca.densify(_cse(loop.signals)),
                                                         ca.densify(ca.jacobian(loop.u_ctrl, loop.u_alg)),
                                                         raw, ca.densify(loop.u_ctrl)]))

    def _build_implicit(self, loop: "_LoopSymbols", common: dict):
        """Implicit mode: the semi-explicit DAE of eq. (20) by IDAS and the Newton rootfinder of the
        consistent u at t_k."""
        cl, X, u_alg = self.closed_loop, loop.X, loop.u_alg
        xdot = cl.plant_function(loop.x, u_alg)[0]
        dae = {"x": X, "z": u_alg, "p": loop.p, "ode": _cse(self._guard(ca.vertcat(xdot, loop.xc_dot), X)),
               "alg": _cse(u_alg - loop.u_ctrl)}
        self._integrator = ca.integrator("interval", "idas", dae, 0.0, cl.Td,
                                         dict(common, calc_ic=True))
        residual = ca.Function("loop_residual", [u_alg, ca.vertcat(X, loop.taps, loop.law)],
                               [u_alg - loop.u_ctrl])
        self._rootfinder = ca.rootfinder("algebraic_loop", "newton", residual,
                                         {"abstol": 1e-12, "max_iter": 50,
                                          "error_on_fail": True})

    def _build_interval(self):
        """One sample interval in MX: record at t_k^+, integrate, shift the taps (``_record``,
        ``_interval``), and ``_step``, which freezes a state outside the bound."""
        cl, opt = self.closed_loop, self.options
        nx, nxc, nt = cl.n_x, cl.n_xc, cl.n_taps
        # Record rows: kept states | u | |∂u/∂u_now| | max|S| | signals (see _row).
        self._n_rec = self._n_rec_state() + 3 + len(cl.signal_names)
        S = ca.MX.sym("S", nx + nxc + nt)
        L = ca.MX.sym("law", 2)
        Xk, Tk = S[:nx + nxc], S[nx + nxc:]
        if cl.mode == "implicit":
            uk = self._rootfinder(Tk[cl.n_y_taps], ca.vertcat(Xk, Tk, L))
            # IDACalcIC (consistent ẋ(t_k), u(t_k)) reports a spurious IDA_LINESEARCH_FAIL (or
            # IDA_CONV_FAIL) when the algebraic correction is zero or below its own tolerance, i.e.
            # when z0 is (nearly) exact; start it a relative 1e-5 off the Newton solution, which it
            # then corrects to the integrator's accuracy.  (1e-7 still failed on 4 of 405 linear
            # loops, e.g. z1 = 1, η = 0, Td = 0.02, law L+ad; 1e-5 on none, with the same accuracy.)
            z0 = uk + 1e-5 * (1 + ca.fabs(uk))
            res = self._integrator(x0=Xk, z0=z0, p=ca.vertcat(Tk, L))
            X_next, u_next = res["xf"], res["zf"]
        else:
            uk = Tk[cl.n_y_taps]
            X_next = self._integrator(x0=Xk, p=ca.vertcat(Tk, L))["xf"]
            u_next = None
        u_k, sig_k, du_k = self._ctrl(Xk, Tk, uk, L)
        if u_next is None:
            u_next = self._ctrl(X_next, Tk, uk, L)[0]
        S_next = ca.vertcat(X_next, cl.shift_taps(Tk, Xk[0], u_next))
        s_max = ca.mmax(ca.fabs(S))
        rec = ca.vertcat(Xk[:self._n_rec_state()], u_k, ca.fabs(du_k), s_max, sig_k)
        self._record = ca.Function("record", [S, L], [rec])
        self._interval = ca.Function("advance", [S, L], [S_next, rec])
        nan = ca.DM.nan(1, 1)
        frozen = ca.Function("frozen", [S, L], [S, ca.vertcat(
            Xk[:self._n_rec_state()], nan, nan, s_max, ca.DM.nan(len(cl.signal_names), 1))])
        switch = ca.Function.conditional("guarded", [frozen], self._interval)
        inside = s_max <= opt.bound  # states and taps (y, u history); False for NaN
        self._step = ca.Function("step", [S, L], switch(inside, S, L))

    def _fallback_interval(self) -> ca.Function:
        """``advance(S, law)`` by CVODES (Adams, the options' tolerances, :data:`FALLBACK_STEPS` ×
        ``max_num_steps``): the fallback of the compiled stepper on an
        interval it cannot integrate (an escape, an overflow), built at its first use."""
        if self._fallback is None:
            cl, opt = self.closed_loop, self.options
            dae, common = self._fallback_parts
            integrator = ca.integrator("fallback", "cvodes", dae, 0.0, cl.Td, dict(
                common, max_num_steps=FALLBACK_STEPS * int(opt.max_num_steps), linear_multistep_method="adams",
                nonlinear_solver_iteration="functional"))
            S, L = ca.MX.sym("S", cl.n_x + cl.n_xc + cl.n_taps), ca.MX.sym("law", 2)
            Xk, Tk = S[:cl.n_x + cl.n_xc], S[cl.n_x + cl.n_xc:]
            uk = Tk[cl.n_y_taps]
            X_next = integrator(x0=Xk, p=ca.vertcat(Tk, L))["xf"]
            S_next = ca.vertcat(X_next, cl.shift_taps(Tk, Xk[0], self._ctrl(X_next, Tk, uk, L)[0]))
            self._fallback = ca.Function("fallback", [S, L], [S_next, self._record(S, L)])
        return self._fallback

    def _integrator_name(self) -> str:
        name, mode = self.options.integrator, self.closed_loop.mode
        if mode == "implicit":
            if name not in ("auto", "idas"):
                raise InputError(f"{name!r} integrates the delayed mode only; the implicit mode (the DAE "
                                 "of eq. 20) needs 'idas' (or 'auto')", "integrator")
            return "idas"
        return DEFAULT_PAIR if name == "auto" else name

    def _compile(self):
        """The compiled stepper from the cache or the C compiler; None (CVODES, said once) without one."""
        cl, opt = self.closed_loop, self.options
        rhs, record = self._stepper_functions
        try:
            stepper = compiled_stepper(rhs, record, Td=cl.Td, n_y_taps=cl.n_y_taps,
                                       n_rec_state=self._n_rec_state(), chunk=opt.chunk, pair=self.integrator)
        except (RuntimeError, SimulationError) as exc:  # no C for this controller, or the compiler failed
            _say_once(f"the compiled stepper is not available for this closed loop ({exc}); "
                      "simulations use CVODES")
            return None
        if stepper is None:
            _say_once("no C compiler found (CC, gcc, cc): simulations use CVODES, interpreted")
        return stepper

    def _guard(self, rhs, X):
        """Freeze each state component once it leaves the divergence bound *inside* an
        interval: a finite-time escape (η̇ ∼ η²) then ends as ``"diverged"`` at the next
        sample instead of exhausting the integrator.  Below the bound the RHS is
        unchanged; component-wise so that the Jacobian keeps its sparsity."""
        return ca.if_else(ca.fabs(X) <= self.options.bound, rhs, ca.DM.zeros(rhs.shape))

    def _row(self, name: str) -> int:
        """Row of a record column: ``"u"``, ``"contraction"``, ``"s_max"``, ``"signals"``."""
        return self._n_rec_state() + ("u", "contraction", "s_max", "signals").index(name)

    def _frozen_record(self, S) -> np.ndarray:
        """Record column of a state that is out of bound or non-finite (no signals)."""
        col = np.full(self._n_rec, np.nan)
        col[:self._n_rec_state()] = S[:self._n_rec_state()]
        col[self._row("s_max")] = np.max(np.abs(S)) if np.all(np.isfinite(S)) else np.nan
        return col

    def _chunk(self, n: int) -> ca.Function:
        if n not in self._chunks:
            self._chunks[n] = self._step.mapaccum(f"chunk{n}", n)
        return self._chunks[n]

    # -- run -------------------------------------------------------------------------------
    def run(self, x0: Optional[StateValues] = None, law: Union[str, Sequence[float]] = "L+ad-R",
            t_final: float = 20.0, *, xc0: Optional[ArrayLike] = None, fast: bool = True) -> SimulationResult:
        """Simulate from plant state ``x0`` (dict by state name or vector) over [0, t_final].

        Parameters
        ----------
        x0 : dict or array_like
            Initial plant state [z; η]; missing names in a dict are 0.
        law : str or array_like
            ``"L"``, ``"L+ad"``, ``"L+ad-R"`` or [a_ad, a_R].
        t_final : float
            Horizon; rounded to the nearest multiple of Td.
        xc0 : array_like, optional
            Initial controller state (default:
            :meth:`ClosedLoop.initial_controller_state` of y(0) = x0[0]).
        fast : bool
            Use the chunked ``mapaccum`` path (default); False runs every
            interval separately (the fallback path).
        """
        cl = self.closed_loop
        x0 = self.closed_loop.plant_state(x0)
        law_name, law_vec = cl.law(law)
        n_total = self._intervals(t_final)
        xc_init = cl.initial_controller_state(x0[0]) if xc0 is None else \
            np.asarray(xc0, dtype=float).ravel()
        if xc_init.size != cl.n_xc or not np.all(np.isfinite(xc_init)):
            raise InputError(f"must be {cl.n_xc} finite numbers", "xc0")
        S = np.concatenate([x0, xc_init, cl.initial_taps(x0[0])])
        start = time.perf_counter()
        with _captured_stderr() as captured:
            compiled = self._stepper is not None and fast
            if compiled:
                outcome = self._advance_compiled(S[:, None], law_vec, n_total, start, True)[0]
            else:
                records, status, reason, k_stop, final = self._advance(S, law_vec, n_total, start, fast)
                outcome = (records, status, reason, k_stop, {}, final)
        wall = time.perf_counter() - start
        return self._finish(outcome, n_total, law_name, law_vec, x0, wall, captured.getvalue(), True,
                            self.integrator if compiled else self._sundials)

    def run_many(self, initial_states: ArrayLike, law: Union[str, Sequence[float]] = "L+ad-R", t_final: float = 20.0,
                 *, signals: bool = True, progress: Progress = None) -> list:
        """Simulate many initial plant states with one law; a list of :class:`SimulationResult`.

        With a compiled stepper the runs advance together, one chunk of sample intervals per
        call of the chunk Function mapped over all of them in ``options.threads`` threads
        (``Function.map(M, "thread", n)``); otherwise one :meth:`run` after another.
        ``options.wall_time`` is the budget of the whole batch: when it runs out, the runs
        not yet finished end with ``"timeout"``.

        Parameters
        ----------
        initial_states : array_like (M, n)
            Plant states [z; η] (rows; columns ``closed_loop.state_names``).
        law, t_final
            As in :meth:`run`.
        signals : bool
            Record the controller signals (False: ``signals`` is empty, as a sweep needs only
            the states and u; faster).
        progress : None, bool or callable, optional
            Told ``progress("runs", done, M)`` (:mod:`nmpnn_design.core.progress`), ``done`` the runs' worth of
            work done so far (a finished run counts 1, one still going k/n of its n sample intervals): after each
            chunk with a compiled stepper, after each run otherwise.  It runs in this thread while the solvers'
            stderr is captured: a callable writes to a stream bound before the call (the bars of ``True`` are).
        """
        cl = self.closed_loop
        x0s = cl.plant_states(initial_states, "initial_states")
        reporter = Reporter(progress, unit="run")
        if self._stepper is None:
            results = []
            for x0 in x0s:
                results.append(self.run(x0, law, t_final))
                reporter("runs", len(results), len(x0s))
            return results
        law_name, law_vec = cl.law(law)
        n_total = self._intervals(t_final)
        S = np.column_stack([np.concatenate([x0, cl.initial_controller_state(x0[0]), cl.initial_taps(x0[0])])
                             for x0 in x0s])
        start = time.perf_counter()
        with _captured_stderr() as captured:
            outcomes = self._advance_compiled(S, law_vec, n_total, start, bool(signals), reporter)
        wall = (time.perf_counter() - start) / len(x0s)
        text = captured.getvalue()
        return [self._finish(o, n_total, law_name, law_vec, x0, wall, text, signals, self.integrator)
                for o, x0 in zip(outcomes, x0s)]

    def _intervals(self, t_final) -> int:
        """Sample intervals of the horizon ``t_final`` (rounded to a multiple of Td)."""
        if isinstance(t_final, bool) or not isinstance(t_final, (int, float)) or \
                not math.isfinite(t_final) or t_final <= 0:
            raise InputError(f"must be a positive finite number, got {t_final!r}", "t_final")
        return max(1, int(round(t_final / self.closed_loop.Td)))

    @property
    def _sundials(self) -> str:
        """The SUNDIALS integrator of the reference / fallback path."""
        return "idas" if self.integrator == "idas" else "cvodes"

    def _finish(self, outcome, n_total, law_name, law_vec, x0, wall, text, signals,
                integrator) -> SimulationResult:
        records, status, reason, k_stop, stats, final = outcome
        res = self._result(records, status, reason, k_stop, n_total, law_name, law_vec, x0, wall, signals)
        messages = _solver_lines(text)
        reason = res.reason
        if res.status == "solver_error" and any("detected for output" in m for m in messages):
            reason += "; the right-hand side became non-finite (overflow) inside the interval"
        return replace(res, reason=reason, solver_messages=messages, integrator=integrator,
                       integrator_stats=stats, final_state=np.array(final, dtype=float).ravel())

    def _advance(self, S, law_vec, n_total, start, fast):
        """Run n_total intervals from S; returns (records list of (n_rec, m) arrays,
        status, reason, index of the stop sample or None, the state S where the run ended)."""
        opt = self.options
        records, k, S = [], 0, np.asarray(S, dtype=float)
        rate = None  # seconds per interval measured on the fast path
        while k < n_total:
            elapsed = time.perf_counter() - start
            if opt.wall_time is not None and elapsed > opt.wall_time:
                records.append(self._record_final(S, law_vec))
                return records, "timeout", f"wall-clock budget {opt.wall_time:g} s exhausted at " \
                                           f"t = {k * self.closed_loop.Td:.6g}", k, S
            n = min(opt.chunk, n_total - k)
            predicted = None if rate is None else rate * n
            if fast and (predicted is None or opt.wall_time is None or elapsed + predicted <= opt.wall_time):
                t0 = time.perf_counter()
                try:
                    S_all, rec = self._chunk(n)(S, law_vec)
                except RuntimeError:
                    pass  # re-run this chunk step by step to keep the partial trajectory
                else:
                    rec = np.array(rec, dtype=float)
                    records.append(rec)
                    S = np.array(S_all[:, -1], dtype=float).ravel()
                    rate = (time.perf_counter() - t0) / n
                    bad = self._first_bad(rec)
                    if bad is not None:
                        return records, None, None, k + bad, S
                    k += n
                    continue
            outcome = self._advance_stepwise(S, law_vec, n, start, k)
            recs, S, status, reason, k_bad = outcome
            if recs.size:
                records.append(recs)
            if status is not None or k_bad is not None:
                return records, status, reason, k_bad, S
            k += n
        records.append(self._record_final(S, law_vec))
        bad = self._first_bad(records[-1])
        return records, None, None, (n_total if bad is not None else None), S

    def _advance_compiled(self, S0, law_vec, n_total, start, signals, progress: Optional[Reporter] = None) -> list:
        """Runs from the columns of S0 by the compiled stepper, all chunks mapped over the runs still
        going; an interval the stepper cannot integrate is integrated by CVODES (:meth:`_advance_stepwise`)
        and recorded in ``fallbacks``.  One (records, status, reason, k_stop, stats, final state) per column.

        The map hands each thread a contiguous block of columns; the columns are dealt out round-robin
        (neighbouring initial states of a grid, which tend to cost alike, go to different threads) and
        the outcomes returned in the original order."""
        opt, cl, st = self.options, self.closed_loop, self._stepper
        M, C = S0.shape[1], st.chunk
        threads = opt.threads or _cpus()
        order = np.argsort(np.arange(M) % min(threads, M), kind="stable")
        S, h, k = np.array(S0, dtype=float)[:, order], np.zeros(M), np.zeros(M, dtype=int)
        runs = [{"records": [], "status": None, "reason": None, "k_stop": None, "done": False,
                 "stats": {"accepted": 0, "rejected": 0, "rhs_evaluations": 0, "fallbacks": []}}
                for _ in range(M)]
        laws = np.tile(np.asarray(law_vec, float)[:, None], (1, M))
        settings = np.tile(np.array([[self.rtol], [self.atol], [opt.bound], [opt.max_num_steps], [0.0]]), (1, M))
        fn = st.mapped(M, threads, signals)
        while True:
            active = [j for j in range(M) if not runs[j]["done"]]
            if not active:
                break
            if opt.wall_time is not None and time.perf_counter() - start > opt.wall_time:
                for j in active:
                    runs[j]["records"].append(self._record_final(S[:, j], law_vec)[:None if signals else
                                                                                   self._row("signals")])
                    runs[j].update(done=True, status="timeout", k_stop=int(k[j]),
                                   reason=f"wall-clock budget {opt.wall_time:g} s exhausted at "
                                          f"t = {k[j] * cl.Td:.6g}")
                break
            n = np.where([r["done"] for r in runs], 0, np.minimum(C, n_total - k))
            settings[4] = n
            S_end, h_end, rec, info = fn(S, h, laws, settings)
            S_end, h, rec, info = (np.array(S_end), np.array(h_end).ravel(), np.array(rec), np.array(info))
            for j in active:
                run, stats = runs[j], runs[j]["stats"]
                done, status = int(info[0, j]), int(info[1, j])
                for i, name in ((2, "accepted"), (3, "rejected"), (4, "rhs_evaluations")):
                    stats[name] += int(info[i, j])
                # on a failed interval its record (taken at t_k^+, before integrating) is checked too
                block = rec[:, j * C: j * C + (done + 1 if status >= 2 else int(n[j]))]
                bad = self._first_bad(block, signals)
                if status >= 2 and bad is None:
                    block = block[:, :done]  # the fallback records that interval again
                if block.size:
                    run["records"].append(block if bad is None else block[:, :bad + 1])
                if bad is not None:
                    run.update(done=True, k_stop=int(k[j]) + bad)
                    continue
                k[j] += done
                S[:, j] = S_end[:, j]
                if status >= 2:  # CVODES integrates the interval the stepper could not
                    stats["fallbacks"].append([float(k[j] * cl.Td), STATUS[status]])
                    cols, S_j, why, reason, k_bad = self._advance_stepwise(S[:, j], law_vec, 1, start, int(k[j]),
                                                                           self._fallback_interval())
                    if cols.size:
                        run["records"].append(cols if signals else cols[:self._row("signals")])
                    if why is not None or k_bad is not None:
                        if why == "solver_error":
                            reason += f" (CVODES fallback, after the compiled stepper's: {STATUS[status]})"
                        run.update(done=True, status=why, reason=reason, k_stop=k_bad)
                        continue
                    S[:, j], h[j] = S_j, 0.0
                    k[j] += 1
                if k[j] >= n_total:
                    final = self._record_final(S[:, j], law_vec)[:None if signals else self._row("signals")]
                    run["records"].append(final)
                    run.update(done=True, k_stop=n_total if self._first_bad(final, signals) is not None else None)
            if progress:
                progress("runs", sum(1.0 if r["done"] else kj / n_total for r, kj in zip(runs, k)), len(runs))
        back = np.argsort(order)
        return [(r["records"], r["status"], r["reason"], r["k_stop"], r["stats"], S[:, j].copy())
                for r, j in ((runs[j], j) for j in back)]

    def _advance_stepwise(self, S, law_vec, n, start, k0, interval=None):
        opt, cl = self.options, self.closed_loop
        interval = interval or self._interval
        cols = []
        for i in range(n):
            if opt.wall_time is not None and time.perf_counter() - start > opt.wall_time:
                cols.append(self._record_final(S, law_vec).ravel())
                return self._stack(cols), S, "timeout", \
                    f"wall-clock budget {opt.wall_time:g} s exhausted at t = {(k0 + i) * cl.Td:.6g}", k0 + i
            if not self._inside(S):
                cols.append(self._frozen_record(S))
                return self._stack(cols), S, None, None, k0 + i
            try:
                S_next, rec = interval(S, law_vec)
            except RuntimeError as exc:
                try:
                    cols.append(np.array(self._record(S, law_vec), dtype=float).ravel())
                except RuntimeError:
                    pass
                t = (k0 + i) * cl.Td
                reason = f"{_solver_message(exc)} while integrating [{t:.6g}, {t + cl.Td:.6g}]"
                if cl.mode == "implicit" and cols and cols[-1][self._row("contraction")] > 0.5:
                    reason += (f"; contraction factor |∂u/∂u_now| = "
                               f"{cols[-1][self._row('contraction')]:.3g} at t = {t:.6g}: the "
                               "algebraic loop (20) is probably losing contraction (Assumption 3)")
                return self._stack(cols), S, "solver_error", reason, k0 + i
            cols.append(np.array(rec, dtype=float).ravel())
            S = np.array(S_next, dtype=float).ravel()
            if self._first_bad(cols[-1][:, None]) is not None:
                return self._stack(cols), S, None, None, k0 + i
        return self._stack(cols), S, None, None, None

    def _record_final(self, S, law_vec) -> np.ndarray:
        if self._inside(S):
            try:
                return np.array(self._record(S, law_vec), dtype=float)
            except RuntimeError:
                pass
        return self._frozen_record(S)[:, None]

    def _n_rec_state(self) -> int:
        cl = self.closed_loop
        return cl.n_x + (cl.n_xc if self.options.store_controller_state else 0)

    def _stack(self, cols) -> np.ndarray:
        return np.column_stack(cols) if cols else np.zeros((self._n_rec, 0))

    def _inside(self, S) -> bool:
        return bool(np.all(np.isfinite(S)) and np.max(np.abs(S)) <= self.options.bound)

    def _first_bad(self, rec, signals: bool = True) -> Optional[int]:
        """First column of a record block that is out of bound, non-finite, or (implicit
        mode) has lost contraction; None when all are fine.  ``signals=False``: the
        contraction and signal rows were not recorded and are not checked."""
        state_u = rec[:self._row("u") + 1]  # recorded states and u
        checked = rec if signals else np.vstack([state_u, rec[self._row("s_max")]])
        bad = ~np.all(np.isfinite(checked), axis=0) | (np.max(np.abs(np.nan_to_num(state_u, nan=np.inf)),
                                                              axis=0) > self.options.bound)
        bad |= ~(rec[self._row("s_max")] <= self.options.bound)
        if self.closed_loop.mode == "implicit":
            bad |= ~(rec[self._row("contraction")] < 1.0)
        idx = np.flatnonzero(bad)
        return int(idx[0]) if idx.size else None

    def _result(self, records, status, reason, k_stop, n_total, law_name, law_vec, x0, wall, signals=True):
        cl, opt = self.closed_loop, self.options
        rec = np.hstack(records) if records else np.zeros((self._n_rec if signals else self._row("signals"), 0))
        if status is None and k_stop is not None:
            rec = rec[:, :k_stop + 1]
            status, reason = self._classify_stop(rec[:, -1], k_stop)
        elif status is not None:
            rec = rec[:, :k_stop + 1]
        else:
            status, reason = "ok", f"simulated [0, {n_total * cl.Td:.6g}] within the bound {opt.bound:g}"
        K = rec.shape[1]
        nx, ns = cl.n_x, self._n_rec_state()
        t = np.arange(K) * cl.Td
        x = rec[:nx].T.copy()
        xc = rec[nx:ns].T.copy() if opt.store_controller_state else None
        u = rec[self._row("u")].copy()
        contraction = rec[self._row("contraction")].copy() if cl.mode == "implicit" else None
        first = self._row("signals")
        signals = {name: rec[first + i].copy() for i, name in enumerate(cl.signal_names)} if signals else {}
        t_stop = n_total * cl.Td if status == "ok" else (k_stop * cl.Td if k_stop is not None
                                                         else (K - 1) * cl.Td)
        return SimulationResult(t=t, x=x, state_names=cl.state_names, u=u, signals=signals,
                                status=status, reason=reason, t_stop=float(t_stop),
                                t_final=float(n_total * cl.Td), mode=cl.mode, law=law_name,
                                law_vector=tuple(map(float, law_vec)), Td=cl.Td, x0=x0,
                                contraction=contraction, xc=xc, wall_time=float(wall),
                                options=dict(opt.to_dict(), rtol=self.rtol, atol=self.atol))

    def _classify_stop(self, col, k) -> tuple:
        cl, opt = self.closed_loop, self.options
        t = k * cl.Td
        u, factor, s_max = (col[self._row(n)] for n in ("u", "contraction", "s_max"))
        state = col[:cl.n_x]
        if not np.all(np.isfinite(state)):
            return "diverged", f"non-finite plant state at t = {t:.6g}"
        big = np.max(np.abs(state)) if state.size else 0.0
        if big > opt.bound:
            i = int(np.argmax(np.abs(state)))
            return "diverged", (f"|{cl.state_names[i]}| = {abs(state[i]):.6g} exceeds the bound "
                                f"{opt.bound:g} at t = {t:.6g}")
        if np.isfinite(u) and abs(u) > opt.bound:
            return "diverged", f"|u| = {abs(u):.6g} exceeds the bound {opt.bound:g} at t = {t:.6g}"
        if not s_max <= opt.bound:
            what = "is non-finite" if not np.isfinite(s_max) else \
                f"exceeds the bound {opt.bound:g} (max |.| = {s_max:.6g})"
            return "diverged", f"the controller state or the delay line {what} at t = {t:.6g}"
        if cl.mode == "implicit" and np.isfinite(factor) and factor >= 1.0:
            return "solver_error", (f"loss of contraction of the algebraic loop (Assumption 3, "
                                    f"eq. 21): |∂u/∂u_now| = {factor:.6g} ≥ 1 at t = {t:.6g}")
        return "diverged", f"non-finite controller output or signal at t = {t:.6g}"


class _LoopSymbols(NamedTuple):
    """The symbols of :meth:`Simulator._build` (SX or MX) and the controller's outputs on them."""

    use_sx: bool
    X: object            # [x; xc]
    taps: object
    law: object          # [a_ad, a_R]
    u_alg: object        # u as an unknown (the algebraic variable of the implicit mode)
    x: object            # the plant part of X
    xc_dot: object
    u_ctrl: object
    signals: object
    p: object            # the integrator's parameters [taps; law]


class _StderrProxy(io.TextIOBase):
    """sys.stderr stand-in that diverts writes of capturing threads to their buffer
    (CasADi prints failing Functions' inputs and SUNDIALS warnings through Python's
    sys.stderr; a failing run is a result, so they go into ``solver_messages``)."""

    def __init__(self, target):
        self.target = target
        self.local = threading.local()

    def write(self, text):
        buf = getattr(self.local, "buffer", None)
        return (buf if buf is not None else self.target).write(text)

    def flush(self):
        if getattr(self.local, "buffer", None) is None:
            self.target.flush()


_PROXY_LOCK = threading.Lock()
_PROXY_STATE = {"proxy": None, "users": 0}


@contextlib.contextmanager
def _captured_stderr():
    with _PROXY_LOCK:
        if _PROXY_STATE["proxy"] is None or sys.stderr is not _PROXY_STATE["proxy"]:
            _PROXY_STATE["proxy"] = _StderrProxy(sys.stderr)
            sys.stderr = _PROXY_STATE["proxy"]
        proxy = _PROXY_STATE["proxy"]
        _PROXY_STATE["users"] += 1
    buffer = io.StringIO()
    previous = getattr(proxy.local, "buffer", None)
    proxy.local.buffer = buffer
    try:
        yield buffer
    finally:
        proxy.local.buffer = previous
        with _PROXY_LOCK:
            _PROXY_STATE["users"] -= 1
            if _PROXY_STATE["users"] == 0 and sys.stderr is proxy:
                sys.stderr = proxy.target
                _PROXY_STATE["proxy"] = None


def _solver_lines(text: str, limit: int = 20) -> tuple:
    """The informative lines of captured CasADi output (no input dumps), deduplicated."""
    keep = []
    for line in text.splitlines():
        line = re.sub(r"^CasADi - \S+ \S+ ", "CasADi ", line.strip())
        if not line or line.startswith(("Function ", "Input ", "[", "Output ")):
            continue
        if line not in keep:
            keep.append(line)
    return tuple(keep[:limit])


_SAID = set()


def _say_once(message: str):
    """A RuntimeWarning the first time a message occurs in this process."""
    if message not in _SAID:
        _SAID.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _cse(expr):
    """Common-subexpression elimination of an SX expression (fewer RHS instructions)."""
    return ca.cse(expr) if isinstance(expr, ca.SX) else expr


def _rebuild_simulator(closed_loop, options, stepper=None):
    return Simulator(closed_loop=closed_loop, options=options, stepper=stepper)


def _solver_message(exc: Exception) -> str:
    """The SUNDIALS / CasADi reason from a nested CasADi error message."""
    text = str(exc).strip().splitlines()
    for line in reversed(text):
        if "returned" in line or "failed" in line.lower() or "error" in line.lower():
            return "solver error: " + line.split(": ", 1)[-1].strip()
    return "solver error: " + (text[-1] if text else type(exc).__name__)


# ---------------------------------------------------------------------------------------
# convenience
# ---------------------------------------------------------------------------------------
def simulate_laws(simulator: "Simulator", laws: Union[str, Sequence[str]] = "all", *, x0, t_final: float) -> dict:
    """Run several laws from the same initial state with one Simulator; ``{law: result}``.

    Parameters
    ----------
    simulator : Simulator
        The closed loop's simulator (e.g. :meth:`Design.simulator <nmpnn_design.design.Design.simulator>`).
    laws : str or sequence of str
        Laws of :data:`~nmpnn_design.model.spec.LAWS`, one of them, or ``"all"``.
    x0, t_final
        As :meth:`Simulator.run`.
    """
    if laws == "all":
        laws = LAWS
    elif isinstance(laws, str):
        laws = (laws,)
    for law in laws:
        if law not in LAWS:
            raise InputError(f"unknown law {law!r}; choose from {LAWS} or 'all'", "law")
    return {law: simulator.run(x0, law, t_final) for law in laws}
