"""The design session: every artifact of one spec, each computed once, lazily.

>>> import nmpnn_design as nd
>>> d = nd.Design("paper_repaired")          # a built-in example name, a TOML path or a DesignSpec
>>> d.spr.holds, d.spr.method                 # exact SPR test of Ḡ (computed now, then kept)
(True, 'exact')
>>> d.report["theorem1.isps"].verdict_word    # every claim of the registry, in order
'holds'
>>> d.certificate()["schema_version"]         # the certificate (schema v7) as a dict
7
>>> d.controller().mode                       # the controller in the spec's feedthrough mode
'delayed'

The CLI, the notebooks, the plots and the main job (:func:`nmpnn_design.pipeline.run_main_job`)
consume a :class:`Design` instead of redesigning: one internal design, one controller build per
mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Optional, Sequence, Union

from .core.errors import AssumptionError, InputError
from .core.memo import Memo
from .core.progress import Progress, Reporter
from .core.verdict import VERDICT_WORDS
from .model.spec import LAWS, DesignSpec

if TYPE_CHECKING:
    from concurrent.futures import Executor

    from matplotlib.axes import Axes
    from matplotlib.figure import FigureBase

    from .closed_loop.basins import BasinResult
    from .closed_loop.options import SimulationOptions
    from .closed_loop.plots import Fig2Reproduction
    from .closed_loop.result import SimulationResult
    from .closed_loop.simulate import Simulator
    from .controller.build import Controller
    from .controller.export import ExportResult
    from .core.types import PathLike, StateValues

__all__ = ["Design", "DesignReport"]


@dataclass(frozen=True, kw_only=True)
class DesignReport:
    """All claims of one design, in registry order.

    Attributes
    ----------
    spec_name : str
    claims : tuple of :class:`~nmpnn_design.claims.Claim`
    """

    spec_name: str
    claims: tuple

    def __getitem__(self, key: str):
        for claim in self.claims:
            if claim.key == key:
                return claim
        raise KeyError(key)

    @property
    def holds(self) -> Optional[bool]:
        """True when every claim holds, False when one fails, else None."""
        verdicts = [c.holds for c in self.claims]
        return False if False in verdicts else (None if None in verdicts else True)

    def __repr__(self) -> str:
        counts = {w: sum(c.verdict_word == w for c in self.claims) for w in VERDICT_WORDS.values()}
        return f"<DesignReport {self.spec_name}: " + ", ".join(f"{v} {k}" for k, v in counts.items()) + ">"

    def to_dict(self) -> dict:
        """Every claim's ``to_dict``, by key."""
        return {"spec": self.spec_name, "claims": [c.to_dict() for c in self.claims]}

    def table(self) -> str:
        """A fixed-width verdict table for the terminal."""
        from .core.format import table

        return table(("claim", "verdict", "method", "reason"),
                     [(c.title, {"holds": "holds", "fails": "FAILS"}.get(c.verdict_word, "undecided"),
                       c.method, c.reason) for c in self.claims])

    def _repr_html_(self) -> str:
        from .core.format import html_table

        return html_table(("claim", "verdict", "method", "reason"),
                          [(c.title, c.verdict_word, c.method, c.reason) for c in self.claims])


class Design:
    """The session that owns one spec's artifacts (docs/architecture.md, "Claims, the Design session and certificates").

    Parameters
    ----------
    spec : DesignSpec, dict, str or Path
        A loaded spec, a spec as the dict TOML reads (:func:`~nmpnn_design.model.spec.load_spec`), a built-in example name
        (``"paper"``) or a TOML path.
    progress : None, bool or callable, optional
        The toolbox's one progress protocol (:mod:`nmpnn_design.core.progress`): a callable
        ``progress(stage, done, total)`` is told each long stage and how far it is; True draws a bar for each
        stage that measures its work and a ``[stage]`` line for the others on stderr; None / False: silent (the
        default).  :meth:`basins` reports through it too (unless told otherwise).
    proof_boxes : int
        Budget of each branch-and-bound search (Assumptions 2 and 3, Section 3), in box evaluations (default
        :data:`~nmpnn_design.proofs.prover.PROOF_BOXES`).  A count, not seconds: the design decides the same on a
        slow machine, and ``verify`` re-runs a search whose claim is stored as undecided with the default
        budget, so a certificate written with a smaller one may be WRONG where the default decides (the
        toolbox's procedure is the default; a smaller budget is for quick exploration).  Replaying a stored
        proof needs no budget.
    allow_large : bool
        Build even when the size estimate (:mod:`nmpnn_design.controller.limits`: memory and time from the
        hidden neurons, taps and controller states) is above the documented limits; otherwise such a
        spec raises :class:`~nmpnn_design.core.errors.SpecError` naming the entry to reduce.
    memo : Memo, optional
        Where computations that depend on the plant and its box only (the sector fit (2)) are kept
        (:class:`~nmpnn_design.core.memo.Memo`): the candidates of one tune search share the search's memo.
        Default: a memo of this Design alone.  Nothing a Design computes is seen by
        :func:`~nmpnn_design.claims.verify.verify_certificate`, which starts from nothing.

    Every property is computed on first use and kept; nothing is computed twice.
    """

    def __init__(self, spec: Union[DesignSpec, str, Path, dict], *,
                 progress: Progress = None,
                 proof_boxes: Optional[int] = None, allow_large: bool = False, memo: Optional[Memo] = None):
        if isinstance(spec, (str, Path)):
            from .model.examples import resolve_spec

            spec = resolve_spec(str(spec))
        elif isinstance(spec, dict):
            from .model.spec import load_spec

            spec = load_spec(spec)
        if not isinstance(spec, DesignSpec):
            raise InputError(f"must be a DesignSpec, a spec dict (as TOML reads it), an example name or a spec path, "
                             f"got {type(spec).__name__}", "spec")
        from .claims.theorem3 import closed_loop_runs
        from .controller.limits import check_size
        from .core.validate import positive_integer
        from .proofs.prover import PROOF_BOXES

        #: The size estimate of the design (:func:`~nmpnn_design.controller.limits.check_size`): building the controller and
        #: the closed-loop claims' runs (:func:`~nmpnn_design.claims.theorem3.closed_loop_runs`: every evidence run
        #: over the longest horizon, and the local-stability analysis); a spec above the limits is refused here,
        #: before anything is built, unless ``allow_large``.
        self.size = check_size(spec, simulations=closed_loop_runs(spec), override=allow_large)
        self.allow_large = allow_large
        self.spec = spec
        self.proof_boxes = PROOF_BOXES if proof_boxes is None else positive_integer(proof_boxes, "proof_boxes")
        self._progress = Reporter(progress)
        self._controllers: dict = {}
        self._simulators: dict = {}
        if memo is not None and not isinstance(memo, Memo):
            raise InputError(f"must be a nmpnn_design.core.memo.Memo, got {type(memo).__name__}", "memo")
        #: The :class:`~nmpnn_design.core.memo.Memo` of this session.
        self.memo = Memo() if memo is None else memo

    def __repr__(self) -> str:
        done = [name for name in ("internal", "contraction", "error_dynamics", "spr", "kyp", "claims")
                if name in self.__dict__]
        return (f"<Design {self.spec.name}: r = {self.plant.r}, dim η = {self.plant.n_eta}; computed: "
                f"{', '.join(done) or 'nothing yet'}; controllers: {', '.join(self._controllers) or 'none'}>")

    def _stage(self, name: str):
        """Report that the stage ``name`` starts (:mod:`nmpnn_design.core.progress`, ``total = 0``)."""
        self._progress(name)

    # -- the plant and its assumptions ----------------------------------------------------
    @property
    def plant(self):
        """The normal-form plant (eq. 1) of the spec."""
        return self.spec.plant

    @cached_property
    def input_sign(self):
        """Assumption 2 on the spec's box (:meth:`NormalFormPlant.check_input_sign`)."""
        self._stage("Assumption 2: sign of db/du")
        return self.plant.check_input_sign(self.spec.sets.full, max_boxes=self.proof_boxes)

    @cached_property
    def contraction(self):
        """Assumption 3, (23) on the spec's box (:func:`~nmpnn_design.model.contraction.check_spec_contraction`)."""
        from .model.contraction import check_spec_contraction

        self._stage("Assumption 3: contraction (23)")
        return check_spec_contraction(self.spec, max_boxes=self.proof_boxes)

    # -- Section 3 -------------------------------------------------------------------------
    @cached_property
    def _internal_outcome(self):
        from .section3.reference import design_internal

        self._stage("Section 3: y_d(eta), P1, k_c, ISPS certificate")
        try:
            return design_internal(self.spec, proof_boxes=self.proof_boxes, memo=self.memo,
                                   progress=self._progress)
        except AssumptionError as exc:
            return exc

    @property
    def internal(self):
        """The Section 3 design (:func:`~nmpnn_design.section3.reference.design_internal`).

        Raises
        ------
        AssumptionError
            When the design cannot be built (see :attr:`internal_failure`).
        """
        outcome = self._internal_outcome
        if isinstance(outcome, AssumptionError):
            raise outcome
        return outcome

    @property
    def internal_failure(self) -> Optional[AssumptionError]:
        """Why the Section 3 design could not be built, or None."""
        outcome = self._internal_outcome
        return outcome if isinstance(outcome, AssumptionError) else None

    # -- Section 4.2 -----------------------------------------------------------------------
    @cached_property
    def error_dynamics(self):
        """G, ρ, Ḡ and their checks, exact (:func:`~nmpnn_design.error_dynamics.linear.error_dynamics_from_spec`)."""
        from .error_dynamics.linear import error_dynamics_from_spec

        return error_dynamics_from_spec(self.spec)

    @cached_property
    def spr(self):
        """The exact SPR test of the exact Ḡ (:func:`~nmpnn_design.error_dynamics.spr.decision.spr_test`)."""
        from .error_dynamics.spr.decision import spr_test

        self._stage("Section 4.2: exact SPR test")
        return spr_test(self.error_dynamics.Gbar)

    @cached_property
    def kyp(self):
        """The KYP certificate (33)–(34) of Ḡ (:func:`~nmpnn_design.error_dynamics.spr.kyp.kyp_certificate`)."""
        from .error_dynamics.spr.kyp import kyp_certificate

        self._stage("Eqs. (33)-(34): KYP certificate")
        return kyp_certificate(self.spr.G, frequency=self.spr)

    # -- Theorem 3 -------------------------------------------------------------------------
    @cached_property
    def small_gain(self):
        """Theorem 3 (:func:`~nmpnn_design.closed_loop.smallgain.check_small_gain`) from the designs above."""
        from .closed_loop.smallgain import check_small_gain

        return check_small_gain(self.spec, internal=self.internal, kyp=self.kyp,
                                error_dynamics=self.error_dynamics)

    # -- the toolbox's own verdicts on the closed loop ------------------------------------------
    @cached_property
    def long_runs(self):
        """The simulation evidence: runs from the origin, x0, every corner and face centre of the certified region and
        interior points, classified by rate, and where the analysed converged ones settle
        (:func:`~nmpnn_design.claims.theorem3.long_runs_of`)."""
        from .claims.theorem3 import STABILITY_OPTIONS, evidence_options, long_runs_of

        along = self.local_stability.along
        radius = [float("nan") if p.transverse_spectral_radius is None else p.transverse_spectral_radius
                  for p in along] if along else None
        return long_runs_of(self.spec, self.simulator(options=evidence_options(self.spec)),
                            self.simulator(options=STABILITY_OPTIONS), self.controller(), radius,
                            progress=self._progress.part("closed loop: "))

    @cached_property
    def local_stability(self):
        """Local stability of the sampled-data loop with the paper's law at its equilibrium
        (:func:`~nmpnn_design.closed_loop.local_stability.local_stability`)."""
        from .claims.theorem3 import PAPER_LAW, STABILITY_OPTIONS, stability_of

        return stability_of(self.spec, self.simulator(options=STABILITY_OPTIONS), self.controller(),
                            progress=self._progress.part(f"closed loop, local stability ({PAPER_LAW}): "))

    # -- claims and certificate --------------------------------------------------------------
    @cached_property
    def claims(self) -> tuple:
        """Every claim of the registry (:mod:`nmpnn_design.claims`)."""
        from .claims.registry import compute_claims

        return compute_claims(self)

    @property
    def report(self) -> DesignReport:
        """Every claim's verdict, method and reason as a table (:class:`DesignReport`: ``table()``, ``to_dict()``,
        rendered in a notebook); the design's diagnostics, which a certificate does not store."""
        return DesignReport(spec_name=self.spec.name, claims=self.claims)

    @cached_property
    def _certificate(self) -> dict:
        from .claims.certificate import build_certificate

        return build_certificate(self)

    def certificate(self) -> dict:
        """The certificate (:mod:`nmpnn_design.claims.certificate`, schema version :data:`~nmpnn_design.claims.certificate.SCHEMA_VERSION`) as a fresh dict."""
        import copy

        return copy.deepcopy(self._certificate)

    def write_certificate(self, path: PathLike) -> Path:
        """Write :meth:`certificate` to ``path`` (strict JSON, parents created); returns the path.  Re-check it with
        :func:`~nmpnn_design.claims.verify.verify_certificate` or ``nmpnn-design verify PATH``.

        Parameters
        ----------
        path : str or Path
            The certificate file (written to a temporary name beside it, then renamed).
        """
        from .claims.certificate import write_certificate

        return write_certificate(self._certificate, path)

    # -- controller, simulation, export ---------------------------------------------------------
    def controller(self, mode: Optional[str] = None) -> Controller:
        """The controller (:func:`~nmpnn_design.controller.build.build_controller`) in ``mode``, built once per mode
        from this session's y_d(η).

        Parameters
        ----------
        mode : {"delayed", "implicit"}, optional
            How the NN's own output enters its input (``nn.feedthrough``, docs/controller-interface.md); default: the
            spec's.
        """
        from .controller.build import build_controller

        mode = self.spec.nn.feedthrough if mode is None else mode
        if mode not in self._controllers:
            self._stage(f"controller ({mode} mode)")
            self._controllers[mode] = build_controller(self.spec, reference=self.internal.reference_function,
                                                       mode=mode)
        return self._controllers[mode]

    def simulator(self, mode: Optional[str] = None, options: Optional[SimulationOptions] = None) -> Simulator:
        """A :class:`~nmpnn_design.closed_loop.simulate.Simulator` of the closed loop with :meth:`controller`,
        kept per (mode, options).

        Parameters
        ----------
        mode : {"delayed", "implicit"}, optional
            The controller's mode (:meth:`controller`); default: the spec's.
        options : SimulationOptions, optional
            Integrator, tolerances, bounds and budgets; default ``SimulationOptions()``.
        """
        from .closed_loop.options import SimulationOptions
        from .closed_loop.simulate import Simulator

        options = SimulationOptions() if options is None else options
        controller = self.controller(mode)
        key = (controller.mode, options)
        if key not in self._simulators:
            self._stage(f"simulator ({controller.mode} mode, integrator {options.integrator})")
            self._simulators[key] = Simulator(self.plant, controller, options)
        return self._simulators[key]

    def simulate(self, law: Optional[str] = None, *, x0: Optional[StateValues] = None, t_final: Optional[float] = None,
                 mode: Optional[str] = None, options: Optional[SimulationOptions] = None) -> SimulationResult:
        """One run of the closed loop (:meth:`Simulator.run <nmpnn_design.closed_loop.simulate.Simulator.run>`).

        Parameters
        ----------
        law : {"L", "L+ad", "L+ad-R"}, optional
            The control law (Fig. 2's three); default: the spec's ``simulation.law``.
        x0 : mapping of state name to value, optional
            The initial plant state; default: the spec's ``simulation.x0``.
        t_final : float, optional
            The horizon (s); default: the spec's ``simulation.t_final``.
        mode, options
            As for :meth:`simulator`.
        """
        sim = self.simulator(mode, options)
        law = self.spec.simulation.law if law is None else law
        return sim.run(self.spec.simulation.x0 if x0 is None else x0, law,
                       self.spec.simulation.t_final if t_final is None else t_final)

    def fig2(self, *, t_final: Optional[float] = None, x0: Optional[StateValues] = None, mode: Optional[str] = None,
             options: Optional[SimulationOptions] = None, path: Optional[PathLike] = None,
             ax: Optional[Sequence[Axes]] = None, fig: Optional[FigureBase] = None) -> Fig2Reproduction:
        """Fig. 2 of the paper for this design (:func:`~nmpnn_design.closed_loop.plots.reproduce_fig2`): the three
        laws from one initial state, with their verdicts.

        Parameters
        ----------
        t_final : float, optional
            The horizon (s); default: the spec's ``simulation.t_final``.
        x0 : mapping of state name to value, optional
            The initial plant state; default: the spec's ``simulation.x0``.
        mode, options
            As for :meth:`simulator`.
        path : str or Path, optional
            Also save the figure there.
        ax : sequence of 4 Axes, optional
            Where to draw the four panels.
        fig : Figure or SubFigure, optional
            Where to draw them instead (a new figure by default).
        """
        from .closed_loop.plots import reproduce_fig2

        return reproduce_fig2(self.spec, self.simulator(mode, options), t_final=t_final, x0=x0,
                              path=path, k_c_value=self.internal.k_c, k_c_source=self.internal.kc_choice.source,
                              ax=ax, fig=fig)

    def basins(self, points: int = 20, *, t_final: Optional[float] = None, mode: Optional[str] = None,
               options: Optional[SimulationOptions] = None, executor: Optional[Executor] = None,
               progress: Progress = None, laws: Optional[Sequence[str]] = None,
               ranges: Optional[Mapping] = None, rates: bool = True) -> BasinResult:
        """Sweep the basins of attraction of the three laws (or ``laws``) over the (z1, η1) operating box
        (:func:`~nmpnn_design.closed_loop.basins.sweep`).

        Parameters
        ----------
        points : int
            Grid points per axis (``points²`` initial states; the other states at 0).
        t_final : float, optional
            The horizon of each run (s); default: the spec's ``simulation.t_final``, with ``rates`` the long runs'
            horizon (:attr:`long_runs`: five time constants of the slowest stable point of the manifold, 100–400 s).
        mode, options
            As for :meth:`simulator`.
        executor : concurrent.futures.Executor, optional
            Where the batches run (a Dask client's executor beyond one machine); default: this process, batched.
        progress : None, bool or callable, optional
            As in ``sweep`` (:mod:`nmpnn_design.core.progress`); default: this session's ``progress``.
        laws : sequence of str, optional
            The laws to sweep; default all three.
        ranges : mapping of state name to (lower, upper), optional
            The grid's axes instead of the spec's z1 and η1 ranges (e.g. another design's operating box, to compare
            two designs on the same box: ``tune`` sweeps every candidate on the user's original box).
        rates : bool
            Classify every run by rate with the classes of the evidence runs (default; ``sweep(..., rates=True)``:
            ``BasinResult.behaviour``: converged with its rate, slowly converging, bounded, drifting, failed,
            diverged — the plant beyond 100 times the certified region; ``plot_basins`` then colors the converged
            points by rate).  False: the fixed window of ``BasinCriteria`` only (what ``tune``'s objective and the
            main job's 20 s figure count).
        """
        from .closed_loop.basins import grid_initial_conditions, operating_ranges, sweep

        ranges = operating_ranges(self.spec) if ranges is None else ranges
        ics = grid_initial_conditions(self.plant.state_names, ranges, points=points)
        if t_final is None:
            t_final = self.long_runs.t_final if rates else self.spec.simulation.t_final
        self._stage(f"basins ({len(ics)} initial conditions)")
        if progress is None:
            progress = True if self._progress.bars else self._progress.callback
        from .claims.theorem3 import certified_region

        return sweep(self.simulator(mode, options), ics, laws=LAWS if laws is None else laws, t_final=t_final,
                     executor=executor, progress=progress, rates=rates, region=certified_region(self.spec))

    @property
    def certification(self):
        """Whether this design is certified: every hypothesis and conclusion of the paper's theorems holds
        (:func:`nmpnn_design.claims.registry.certification` of :attr:`claims`), with the claims that do not."""
        from .claims.registry import certification

        return certification(self.claims)

    def export(self, directory: PathLike, *, mode: Optional[str] = None, allow_uncertified: bool = False,
               **kwargs) -> ExportResult:
        """Export :meth:`controller` (:func:`~nmpnn_design.controller.export.export_controller`), its files headed by
        :attr:`certification`.

        Parameters
        ----------
        directory : path
        mode : str, optional
        allow_uncertified : bool
            An uncertified design (a hypothesis or conclusion of the paper's theorems does not hold) is refused
            unless True: its controller can then be studied elsewhere, and every file says NOT CERTIFIED with
            the failing claims.
        **kwargs
            Passed on to :func:`~nmpnn_design.controller.export.export_controller`.

        Raises
        ------
        InputError
            (parameter ``allow_uncertified``) the design is not certified and ``allow_uncertified`` is False.
        """
        from .controller.export import DEFAULT_VECTORS, export_controller
        from .controller.limits import check_vectors

        if not isinstance(allow_uncertified, bool):
            raise InputError(f"must be True or False, got {allow_uncertified!r}", "allow_uncertified")
        n_vectors = kwargs.get("n_vectors", DEFAULT_VECTORS)
        if isinstance(n_vectors, int):           # priced before the claims are computed (a bad value: export says)
            check_vectors(self.size.n_xc, n_vectors, override=self.allow_large)
        verdict = self.certification
        if not verdict.certified and not allow_uncertified:
            raise InputError(f"refused: {verdict.summary()}; pass allow_uncertified=True (CLI: --allow-uncertified) "
                             "to export it for study, the files then say NOT CERTIFIED", "allow_uncertified")
        self._stage("export")
        return export_controller(self.controller(mode), directory, spec=self.spec, certification=verdict,
                                 **{"allow_large": self.allow_large, **kwargs})
