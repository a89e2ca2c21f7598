"""The main job as a library function: a design end to end, from one :class:`~nmpnn_design.design.Design`.

:func:`run_main_job` writes and re-verifies the certificate, reproduces Fig. 2, sweeps the basins
of attraction of the three laws over the (z1, η1) operating box, exports the controller, and
returns what it made (:class:`MainJobResult`).  ``nmpnn-design example NAME`` is a thin wrapper.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

from .core.errors import InputError
from .core.files import write_text
from .core.progress import Progress, Reporter
from .design import Design

if TYPE_CHECKING:
    from .core.types import PathLike

__all__ = ["MainJobResult", "file_stem", "run_main_job"]


@dataclass(frozen=True, kw_only=True)
class MainJobResult:
    """What :func:`run_main_job` made.

    Attributes
    ----------
    design : Design
    out : Path
    certificate_path : Path
    verification : VerificationReport
        The re-verification of the written certificate.
    fig2 : Fig2Reproduction
    basins : BasinResult
    export : ExportResult
    files : tuple of Path
    integrator : str
        What integrated Fig. 2 and the basins (``"dopri5"``: the compiled stepper).
    wall_time : float
    """

    design: Design
    out: Path
    certificate_path: Path
    verification: object
    fig2: object
    basins: object
    export: object
    files: tuple
    integrator: str
    wall_time: float

    @property
    def holds(self) -> bool:
        """True when the written certificate re-verified."""
        return self.verification.passed

    def __repr__(self) -> str:
        return (f"<MainJobResult {self.design.spec.name}: certificate "
                f"{'re-verified' if self.holds else 'NOT verified'}, {len(self.files)} files in {self.out}, "
                f"{self.wall_time:.1f} s>")

    def summary(self) -> str:
        spec = self.design.spec
        lines = [self.design.certification.summary(), "", f"example {spec.name}: {spec.description}", "",
                 self.design.report.table(), "",
                 f"certificate {self.certificate_path}: " + ("re-verified, every claim confirmed"
                                                           if self.verification.passed else
                                                           "VERIFICATION FAILED\n" + self.verification.table()),
                 "", self.fig2.summary(), "",
                 f"basins over {', '.join(self.basins.axes)} ({self.basins.initial_conditions.shape[0]} initial conditions, "
                 f"{self.basins.wall_time:.1f} s wall time, {self.integrator}):"]
        lines += [f"  {law:7s} " + ", ".join(f"{k} {v}" for k, v in self.basins.counts(law).items())
                  for law in self.basins.laws]
        lines += ["", f"written to {self.out}/: " + ", ".join(p.name for p in self.files)
                  + f"   ({self.wall_time:.1f} s)"]
        return "\n".join(lines)


def file_stem(name: str) -> str:
    """``name`` (a spec's, which is the author's text) as a file name: letters, digits, ``.``, ``_`` and ``-`` kept,
    any other run of characters one ``_``, at most 64 characters, never empty or hidden (``"spec"`` then).

    >>> file_stem("my plant / v2")
    'my_plant_v2'
    """
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")[:64]
    return stem or "spec"


def run_main_job(design: Design, out: PathLike, *, basin_points: int = 20, t_final: Optional[float] = None,
                 integrator: str = "auto", progress: Progress = None) -> MainJobResult:
    """Run the main job of ``design`` into the directory ``out``.

    The main job studies any design, certified or not (the paper's own example is not: (23) fails): its summary
    starts with the design's :attr:`~nmpnn_design.design.Design.certification` (``CERTIFIED: ...`` or
    ``NOT CERTIFIED: ...`` with the failing claims), and an uncertified design's exported controller is written with
    every file saying so (``Design.export(allow_uncertified=True)``).

    Parameters
    ----------
    design : Design
    out : str or Path
        Created if needed.  Files: ``<name>_certificate.json``, ``<name>_fig2.png``,
        ``<name>_basins.png``, ``<name>_basins.json``, ``controller/``, ``<name>`` the spec's name made safe for a
        file name (:func:`file_stem`).
    basin_points : int
        Grid points per axis of the basin sweep (``basin_points²`` runs per law), ≥ 2.
    t_final : float, optional
        Horizon of Fig. 2 and of the basins (default: the spec's).
    integrator : str
        :attr:`~nmpnn_design.closed_loop.options.SimulationOptions.integrator` of Fig. 2 and the basins
        (``"auto"``: the compiled stepper, compiled once per design and cached; CVODES without a
        C compiler, said once).
    progress : None, bool or callable, optional
        Told each stage of the main job as ``progress("main job (12.3 s): stage", 0, 0)`` and the basins' runs
        (:mod:`nmpnn_design.core.progress`).
    """
    from .claims.certificate import load_certificate
    from .claims.verify import verify_certificate
    from .closed_loop.options import SimulationOptions
    from .closed_loop.plots import plot_basins

    if isinstance(basin_points, bool) or not isinstance(basin_points, int) or basin_points < 2:
        raise InputError(f"must be an integer ≥ 2, got {basin_points!r}", "basin_points")
    from .controller.limits import check_size

    t_final = design.spec.simulation.t_final if t_final is None else float(t_final)
    check_size(design.spec, export=True, simulations=3, basin_points=basin_points, t_final=t_final,
               override=design.allow_large)
    started = time.perf_counter()
    name = file_stem(design.spec.name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    reporter = Reporter(progress)

    def stage(text: str):
        reporter(f"main job ({time.perf_counter() - started:.1f} s): {text}")

    stage("design and checks")
    cert_path = design.write_certificate(out / f"{name}_certificate.json")
    verification = verify_certificate(load_certificate(cert_path))

    options = SimulationOptions(integrator=integrator)
    stage("Fig. 2")
    fig2_path = out / f"{name}_fig2.png"
    fig2 = design.fig2(t_final=t_final, path=fig2_path, options=options)

    stage(f"basins ({basin_points}x{basin_points} initial conditions, 3 laws)")
    basins = design.basins(basin_points, t_final=t_final, options=options, progress=progress, rates=False)
    basins_png, basins_json = out / f"{name}_basins.png", out / f"{name}_basins.json"
    plot_basins(basins, title=f"{design.spec.name}: basins of attraction, t ∈ [0, {t_final:g}] s (fixed window; by rate: "
                                    "Design.basins())").savefig(
        basins_png, dpi=110)
    write_text(basins_json, json.dumps(basins.to_dict(), indent=1) + "\n")

    stage("export")
    export = design.export(out / "controller", allow_uncertified=True)     # a study: the files say NOT CERTIFIED
    return MainJobResult(design=design, out=out, certificate_path=cert_path, verification=verification,
                         fig2=fig2, basins=basins, export=export,
                         files=(cert_path, fig2_path, basins_png, basins_json, out / "controller"),
                         integrator=basins.integrator, wall_time=time.perf_counter() - started)
