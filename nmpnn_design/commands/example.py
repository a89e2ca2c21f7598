"""``nmpnn-design example NAME --out DIR``: the main job on a built-in example.

Runs every design step and check (the certificate), re-verifies the certificate, reproduces
Fig. 2, sweeps the basins of attraction of the three laws over the (z1, η) operating box,
exports the controller, and prints the verdict table.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from ..basins import grid_initial_conditions, sweep
from ..certificate import build_certificate, write_certificate
from ..controller import build_controller
from ..design import run_design
from ..examples import EXAMPLES, load_example
from ..export import export_controller
from ..plots import plot_basins, reproduce_fig2
from ..simulate import SimulationOptions, Simulator
from ..verify import verify_certificate

HELP = "run a built-in example end to end: certificate, Fig. 2, basins, exported controller"


def add_arguments(parser):
    parser.add_argument("name", choices=EXAMPLES, help="built-in example")
    parser.add_argument("--out", type=Path, default=Path("nmpnn-out"),
                        help="output directory (default: ./nmpnn-out)")
    parser.add_argument("--basin-points", type=int, default=20,
                        help="grid points per axis of the (z1, eta) basin sweep (default 20: 400 runs per law)")
    parser.add_argument("--tf", type=float, default=None, help="horizon of Fig. 2 and the basins (s)")
    parser.add_argument("--no-jit", dest="jit", action="store_false",
                        help="interpret the basin sweep's integrator instead of compiling it with the C "
                             "compiler (slower sweep, no compiler needed)")


def _step(name: str, started: float):
    print(f"[{time.perf_counter() - started:6.1f} s] {name}", file=sys.stderr, flush=True)


def run(args) -> int:
    started = time.perf_counter()
    spec = load_example(args.name)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_final = spec.simulation.t_final if args.tf is None else args.tf

    _step("design and checks", started)
    report = run_design(spec)
    cert_path = write_certificate(build_certificate(spec, report), out / f"{args.name}_certificate.json")
    verification = verify_certificate(json.loads(cert_path.read_text(encoding="utf-8")))

    _step("Fig. 2", started)
    fig2 = reproduce_fig2(spec, t_final=t_final, path=out / f"{args.name}_fig2.png")

    _step(f"basins ({args.basin_points}x{args.basin_points} initial conditions, 3 laws)", started)
    ranges = {"z1": spec.sets.z.range_of("z1"), spec.plant.symbols.eta_names[0]:
              spec.sets.eta.range_of(spec.plant.symbols.eta_names[0])}
    jit = args.jit and shutil.which("gcc") is not None      # CasADi's shell compiler calls gcc
    if args.jit and not jit:
        print("no gcc found: the basin sweep runs interpreted (slower)", file=sys.stderr)
    simulator = Simulator.from_spec(spec, options=SimulationOptions(jit=jit))
    ics = grid_initial_conditions(spec.plant.state_names, ranges, points=args.basin_points)
    basins = sweep(simulator, ics, t_final=t_final)
    plot_basins(basins, title=f"{spec.name}: basins of attraction, t ∈ [0, {t_final:g}] s").savefig(
        out / f"{args.name}_basins.png", dpi=110)
    (out / f"{args.name}_basins.json").write_text(json.dumps(basins.to_dict(), indent=1) + "\n")

    _step("export", started)
    export_controller(build_controller(spec), out / "controller", spec=spec)

    print(f"example {args.name}: {spec.description}\n")
    print(report.table())
    print(f"\ncertificate {cert_path}: " + ("re-verified, every claim confirmed" if verification.passed
                                          else "VERIFICATION FAILED\n" + verification.table()))
    print("\n" + fig2.summary())
    print(f"\nbasins over {ranges} ({len(ics)} initial conditions, {basins.wall_time:.1f} s):")
    for law in basins.laws:
        print(f"  {law:7s} " + ", ".join(f"{k} {v}" for k, v in basins.counts(law).items()))
    print(f"\nwritten to {out}/: {cert_path.name}, {args.name}_fig2.png, {args.name}_basins.png, "
          f"{args.name}_basins.json, controller/   ({time.perf_counter() - started:.1f} s)")
    return 0 if verification.passed else 1
