"""Export of the controller for other tools: ``.casadi`` files, C code, README, test vectors.

:func:`export_controller` writes into one directory:

``controller.casadi``, ``controller_step.casadi``
    The Functions serialized with ``casadi.Function.save`` (load with
    ``casadi.Function.load``; any CasADi ≥ the writing version).
``nmpnn_controller.c``, ``nmpnn_controller.h``
    C code of every code-generatable Function (``casadi.CodeGenerator`` with
    ``with_header``).  ``controller`` is left out when b̂⁻¹ has no closed form
    (it contains a Newton rootfinder, which CasADi cannot generate);
    ``controller_step`` always has C code (unrolled Newton).
``nmpnn_controller_main.c``, ``<function>_in.txt``, ``<function>_out.txt`` (``driver=True``)
    Standalone C driver (CodeGenerator option ``main``): ``./driver <function>``
    reads the input nonzeros from stdin in the format of
    ``casadi.Function.generate_in`` and prints the output nonzeros in the format
    of ``generate_out``; the two text files are the first test vector of each
    Function in those formats.
``nmpnn_controller_mex.c`` (``mex=True``)
    MATLAB MEX gateway (option ``mex``): ``mex nmpnn_controller_mex.c``, then
    ``nmpnn_controller_mex('controller_step', xc, y, eta, taps, law)``.
``nmpnn_controller_sfun.c``, ``nmpnn_controller_sfun.h``, ``sfun_<function>.c`` (``sfunction=True``)
    Simulink level-2 C S-functions (option ``with_sfunction``), one block per
    Function, ports in the Function's input/output order.
``interface.json``
    Machine-readable layout: state slices, signal/tap/ζ names, Td, mode, laws.
``test_vectors.json``
    Random inputs and the outputs of the Python Functions (floats written with
    ``repr``, i.e. exactly), for checking a port; inputs in ``fn.name_in()``
    order, outputs in ``fn.name_out()`` order.
``README.md``
    Inputs, outputs and state layout in words.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Optional

import casadi as ca
import numpy as np

from ..core.errors import InputError
from ..core.files import atomic_path, write_text
from ..core.jsonable import dataclass_to_dict
from ..core.verdict import Brief
from .build import LAW_VECTORS, Controller
from .limits import check_vectors

if TYPE_CHECKING:
    from ..core.types import PathLike
    from ..model.spec import DesignSpec

__all__ = ["C_BASENAME", "C_TARGETS", "ExportResult", "random_inputs", "evaluate_named", "export_controller"]

C_BASENAME = "nmpnn_controller"

#: Extra C targets: keyword of :func:`export_controller` -> (file suffix, CodeGenerator options).
C_TARGETS = {"driver": ("_main", {"main": True}),
             "mex": ("_mex", {"mex": True}),
             "sfunction": ("_sfun", {"with_sfunction": True})}


@dataclass(frozen=True, kw_only=True, repr=False)
class ExportResult(Brief):
    """What :func:`export_controller` wrote.

    Attributes
    ----------
    directory : str
    files : dict
        Role -> path (``"controller"``, ``"controller_step"``, ``"c_source"``,
        ``"c_header"``, ``"interface"``, ``"test_vectors"``, ``"readme"``; with
        the extra targets ``"driver_source"``, ``"<function>_in"``,
        ``"<function>_out"``, ``"mex_source"``, ``"sfunction_source"``,
        ``"sfunction_header"``, ``"sfunction_<function>"``).
    c_functions : tuple
        Names of the Functions in the C file.
    skipped_c : dict
        Function name -> reason it has no C code.
    n_vectors : int
        Test vectors per Function.
    """

    directory: str
    files: dict
    c_functions: tuple
    skipped_c: dict
    n_vectors: int

    _key_numbers = ("n_vectors", "c_functions")

    def _headline(self) -> str:
        return f"{len(self.files)} files in {self.directory}"

    def to_dict(self) -> dict:
        return dataclass_to_dict(self)


def _functions(controller: Controller) -> dict:
    return {"controller": controller.function, "controller_step": controller.step_function}


def random_inputs(controller: Controller, fn: ca.Function, rng: np.random.Generator,
                  ranges: Optional[dict] = None) -> dict:
    """Random named inputs of ``fn`` (a controller or step Function).

    xc = xc0 + 0.1·N(0, 1) (φ kept ≥ 0), y, η, u-taps and u_now uniform in
    ``ranges`` (``{"y": (lo, hi), "eta": (lo, hi), "u": (lo, hi)}``, default ±1),
    the law one of the three of Fig. 2.
    """
    ranges = {"y": (-1.0, 1.0), "eta": (-1.0, 1.0), "u": (-1.0, 1.0), **(ranges or {})}
    xc = controller.xc0 + 0.1 * rng.normal(size=controller.n_xc)
    phi = controller.state_layout["phi"]
    xc[phi] = np.abs(xc[phi])
    values = {
        "xc": xc,
        "y": np.array([rng.uniform(*ranges["y"])]),
        "eta": rng.uniform(*ranges["eta"], size=fn.numel_in("eta")),
        "taps": np.concatenate([rng.uniform(*ranges["y"], size=controller.n_y_taps),
                                rng.uniform(*ranges["u"], size=controller.n_u_taps)]),
        "u_now": np.array([rng.uniform(*ranges["u"])]),
        "law": np.array(list(LAW_VECTORS.values())[rng.integers(len(LAW_VECTORS))]),
    }
    return {name: values[name] for name in fn.name_in()}


def evaluate_named(fn: ca.Function, inputs: dict) -> dict:
    """Outputs of ``fn`` by name as flat float arrays, in ``fn.name_out()`` order."""
    out = fn.call({k: ca.DM(np.asarray(v, float)) for k, v in inputs.items()})
    return {k: np.array(out[k], dtype=float).ravel(order="F") for k in fn.name_out()}


#: Random test vectors per Function written by default.
DEFAULT_VECTORS = 8


def export_controller(controller: Controller, out_dir: PathLike, *, spec: Optional[DesignSpec] = None, n_vectors: int = DEFAULT_VECTORS,
                      seed: int = 0, driver: bool = True, mex: bool = True,
                      sfunction: bool = True, certification: Optional[Mapping] = None,
                      allow_large: bool = False) -> ExportResult:
    """Write the controller's Functions, C code, README and test vectors into ``out_dir``.

    Parameters
    ----------
    controller : Controller
        From :func:`nmpnn_design.controller.build.build_controller`.
    out_dir : path
        Created if missing; existing files of the same names are overwritten.
    spec : DesignSpec, optional
        Its boxes set the ranges of the random test inputs and its name goes
        into the README.
    n_vectors : int
        Random test vectors per Function.
    seed : int
    driver, mex, sfunction : bool
        Also write the standalone C driver (with its ``generate_in`` /
        ``generate_out`` files), the MATLAB MEX source, the Simulink
        S-functions (:data:`C_TARGETS`).
    certification : Certification, optional
        The verdict of the design the controller comes from
        (:func:`nmpnn_design.claims.registry.certification`, ``Design.certification``): its summary
        heads the README and every C file, and ``interface.json`` holds it with the failing
        claims.  Without it the files say that the certification is unknown.  (The refusal to
        export an uncertified design is :meth:`nmpnn_design.design.Design.export`'s.)
    allow_large : bool
        Write also more test vectors than the size limits allow (:func:`nmpnn_design.controller.limits.check_vectors`,
        checked before any file is written).
    """
    if not isinstance(controller, Controller):
        raise InputError(f"must be a Controller (build_controller), got {type(controller).__name__}",
                         "controller")
    if isinstance(n_vectors, bool) or not isinstance(n_vectors, int) or n_vectors < 1:
        raise InputError(f"must be a positive integer, got {n_vectors!r}", "n_vectors")
    if not isinstance(allow_large, bool):
        raise InputError(f"must be True or False, got {allow_large!r}", "allow_large")
    check_vectors(controller.n_xc, n_vectors, override=allow_large)
    targets = {"driver": driver, "mex": mex, "sfunction": sfunction}
    for key, value in targets.items():
        if not isinstance(value, bool):
            raise InputError(f"must be True or False, got {value!r}", key)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    functions = _functions(controller)
    files = {}
    for name, fn in functions.items():
        path = out / f"{name}.casadi"
        with atomic_path(path) as tmp:
            fn.save(str(tmp))
        files[name] = str(path)

    skipped = {}
    if controller.inverse_method == "rootfinder":
        skipped["controller"] = ("contains CasADi's Newton rootfinder for b̂⁻¹ (no code generation); "
                                 "use controller_step, which unrolls Newton")
    c_functions = {name: fn for name, fn in functions.items() if name not in skipped}
    files["c_source"] = _generate_c(c_functions, out, C_BASENAME, {"with_header": True})
    files["c_header"] = str(out / f"{C_BASENAME}.h")
    for target in (t for t, wanted in targets.items() if wanted):
        suffix, options = C_TARGETS[target]
        files[f"{target}_source"] = _generate_c(c_functions, out, C_BASENAME + suffix, options)
    if sfunction:
        files["sfunction_header"] = str(out / f"{C_BASENAME}_sfun.h")
        files.update({f"sfunction_{name}": str(out / f"sfun_{name}.c") for name in c_functions})

    verdict = _certification_entry(certification)
    for path in [p for p in files.values() if p.endswith((".c", ".h"))]:
        _prepend(Path(path), f"/* {_comment_safe(verdict['summary'])} */\n")
    interface = _interface(controller, spec)
    interface["certification"] = verdict
    files["interface"] = _write_json(out / "interface.json", interface)

    ranges = None
    if spec is not None:
        ranges = {"y": spec.sets.z.range_of("z1"), "u": spec.sets.u.range_of("u"),
                  "eta": (float(np.min(spec.sets.eta.lower)), float(np.max(spec.sets.eta.upper)))}
    rng = np.random.default_rng(seed)
    vectors = {}
    for name, fn in functions.items():
        cases = []
        for _ in range(n_vectors):
            inputs = random_inputs(controller, fn, rng, ranges)
            outputs = evaluate_named(fn, inputs)
            cases.append({"inputs": {k: np.asarray(v, float).ravel().tolist() for k, v in inputs.items()},
                          "outputs": {k: v.tolist() for k, v in outputs.items()}})
        vectors[name] = cases
        if driver and name in c_functions:
            files[f"{name}_in"], files[f"{name}_out"] = _driver_files(fn, cases[0], out / name)
    files["test_vectors"] = _write_json(out / "test_vectors.json",
                                        {"format": "nmpnn-design test vectors 1", "functions": vectors})
    readme = write_text(out / "README.md",
                        _readme(controller, spec, tuple(c_functions), skipped, n_vectors, targets, verdict))
    files["readme"] = str(readme)
    return ExportResult(directory=str(out), files=files, c_functions=tuple(c_functions), skipped_c=skipped,
                        n_vectors=n_vectors)


def _certification_entry(certification) -> dict:
    """What the files say of the design's verdict (``interface.json["certification"]``)."""
    if certification is None:
        return {"certified": None, "summary": "CERTIFICATION UNKNOWN: exported from a controller without the claims "
                                              "of its design (nmpnn-design verify its certificate)", "failing": []}
    return certification.to_dict()


def _comment_safe(text: str) -> str:
    return text.replace("*/", "* /").replace("\n", " ")


def _prepend(path: Path, line: str) -> None:
    write_text(path, line + path.read_text(encoding="utf-8"))


def _generate_c(functions: dict, out: Path, basename: str, options: dict) -> str:
    """Generate ``basename.c`` (and what ``options`` add) with every Function of ``functions`` in ``out``.

    CasADi 3.8 writes the ``sfun_<function>.c`` files of ``with_sfunction`` into
    the working directory whatever the prefix of ``generate``, hence the chdir — into a fresh folder inside
    ``out``, whose files are then renamed into ``out`` (each appears whole or not at all).
    """
    cg = ca.CodeGenerator(f"{basename}.c", options)
    for fn in functions.values():
        cg.add(fn)
    target = Path(out).absolute()               # (a relative ``out`` means nothing inside the chdir)
    with tempfile.TemporaryDirectory(dir=target, prefix=".generate-") as tmp, contextlib.chdir(tmp):
        cg.generate("")
        for name in sorted(os.listdir(".")):
            os.replace(name, target / name)
    return str(out / f"{basename}.c")


def _driver_files(fn: ca.Function, case: dict, stem: Path) -> tuple:
    """``stem_in.txt`` / ``stem_out.txt``: one test vector in the driver's text format."""
    path_in, path_out = f"{stem}_in.txt", f"{stem}_out.txt"
    with atomic_path(path_in) as tmp:
        fn.generate_in(str(tmp), [ca.DM(case["inputs"][k]) for k in fn.name_in()])
    with atomic_path(path_out) as tmp:
        fn.generate_out(str(tmp), [ca.DM(case["outputs"][k]) for k in fn.name_out()])
    return path_in, path_out


def _write_json(path: Path, data) -> str:
    return str(write_text(path, json.dumps(data, indent=1) + "\n"))


def _signature(fn: ca.Function) -> dict:
    return {"inputs": {n: fn.numel_in(n) for n in fn.name_in()},
            "outputs": {n: fn.numel_out(n) for n in fn.name_out()}}


def _interface(controller: Controller, spec) -> dict:
    d = controller.to_dict()
    d["spec"] = getattr(spec, "name", None)
    d["xc0"] = controller.xc0.tolist()
    d["laws"] = {k: list(v) for k, v in LAW_VECTORS.items()}
    d["functions"] = {name: _signature(fn) for name, fn in _functions(controller).items()}
    return d


def _targets_text(c_functions, targets) -> str:
    """README paragraphs of the extra C targets that were written."""
    step = "controller_step"                      # always generatable (unrolled Newton)
    text = {
        "driver": f"""- `{C_BASENAME}_main.c`: standalone driver (CasADi `main`).  Build
  `gcc -O2 {C_BASENAME}_main.c -o driver -lm`, run `./driver {step} < {step}_in.txt`:
  it reads the nonzeros of all inputs (whitespace separated, in input order) from stdin and
  prints the nonzeros of all outputs (in output order) on one line.  `<function>_in.txt` /
  `<function>_out.txt` hold the first test vector in these formats
  (`casadi.Function.generate_in` / `generate_out` write and read them).""",
        "mex": f"""- `{C_BASENAME}_mex.c`: MATLAB MEX gateway (CasADi `mex`).  In MATLAB:
  `mex {C_BASENAME}_mex.c`, then e.g.
  `[xc_next, u, signals, taps_next] = {C_BASENAME}_mex('{step}', xc, y, eta, taps, law)`.""",
        "sfunction": f"""- `{C_BASENAME}_sfun.c` / `.h` and {", ".join(f"`sfun_{f}.c`" for f in c_functions)}: Simulink
  level-2 C S-functions (CasADi `with_sfunction`; `real_T`/`int_T` types), one block per
  Function, input and output ports in the order of the signatures below, all inputs direct
  feedthrough, inherited sample time, no internal state: feed `xc_next`/`taps_next` back through
  Unit Delay blocks (initial value `xc0`).  Build in MATLAB:
  `mex sfun_{step}.c {C_BASENAME}_sfun.c`.""",
    }
    return "".join("\n" + text[t] for t, wanted in targets.items() if wanted)


def _verdict_text(verdict: dict) -> str:
    """The README's paragraph on the design's verdict."""
    if verdict["certified"] is True:
        return f"**{verdict['summary']}** (the design's certificate)."
    if verdict["certified"] is None:
        return f"**{verdict['summary']}**."
    rows = "\n".join(f"- `{f['key']}` {f['verdict']}: {f['reason']}" for f in verdict["failing"])
    return ("**NOT CERTIFIED**: this controller comes from a design whose claims below do not hold; it is "
            "exported for study only (`--allow-uncertified`), the paper's guarantees do not apply to it.\n\n" + rows)


def _readme(controller: Controller, spec, c_functions, skipped, n_vectors, targets, verdict) -> str:
    c = controller
    layout_rows = "\n".join(f"| `{k}` | {s.start} | {s.stop} | {s.stop - s.start} |"
                            for k, s in c.state_layout.items())
    taps = ", ".join(c.delay_line.tap_names)
    zeta = ", ".join(c.delay_line.zeta_names)
    signals = ", ".join(f"`{s}`" for s in c.signal_names)
    skipped_text = "".join(f"\n- `{k}` has no C code: {v}." for k, v in skipped.items())
    name = getattr(spec, "name", "the given design")
    targets_text = _targets_text(c_functions, targets)
    return f"""# nmpnn-design controller export ({name})

{_verdict_text(verdict)}

Adaptive NN output-feedback controller of the paper (Sections 4-5), written by
`nmpnn-design export`.  Feedthrough mode of `controller`: **{c.mode}**; b̂⁻¹ by
**{c.inverse_method}**; y_d^(r): **{c.yd_derivative}**; Td = {c.Td} s; n1 = {c.n1}; r = {c.r};
m = {c.mlp.m} hidden tanh neurons; ζ has {c.n_zeta} entries: {zeta}.

## Files

- `controller.casadi`, `controller_step.casadi`: `casadi.Function.load(path)`.
- `{C_BASENAME}.c` / `.h`: C code of {", ".join(f"`{f}`" for f in c_functions)}
  (CasADi calling convention: `int f(const casadi_real** arg, casadi_real** res,
  casadi_int* iw, casadi_real* w, int mem)`; `f_work` gives the work sizes).
  Compile e.g. `gcc -O2 -shared -fPIC {C_BASENAME}.c -o lib{C_BASENAME}.so -lm`
  and load with `casadi.external("controller", "./lib{C_BASENAME}.so")`.{skipped_text}{targets_text}
- `interface.json`: the layout below and the initial state `xc0`, machine-readable.
- `test_vectors.json`: {n_vectors} random input sets per Function and the outputs of the
  Python Functions (compare a port against them); inputs and outputs in the order of the
  signatures below.

The tests of nmpnn-design build the driver with gcc and compare it with the Python Functions
(relative error ≤ 1e-12), and compile the MEX and S-function sources with gcc against minimal
stand-ins of `mex.h` / `simstruc.h`; they are not run inside MATLAB or Simulink.

## `controller(xc, y, eta, taps, u_now, law) -> (xc_dot, u, signals)`

Continuous time: integrate `xc_dot` together with the plant.

| input | size | meaning |
|---|---|---|
| `xc` | {c.n_xc} | controller state (layout below); initial value `xc0` in `interface.json` |
| `y` | 1 | measured output y(t) = z1(t) |
| `eta` | {c.function.numel_in("eta")} | measured internal state η(t), used by y_d(η) |
| `taps` | {c.n_taps} | delay-line samples held on [t_k, t_k+1): {taps} |
| `u_now` | 1 | u(t) inside ζ in implicit mode (the closed loop imposes u_now = u); ignored in delayed mode |
| `law` | 2 | [a_ad, a_R]: L = [0, 0], L+ad = [1, 0], L+ad-R = [1, 1] (Fig. 2) |

Outputs: `xc_dot` ({c.n_xc}), `u` (1) = b̂⁻¹(y, v), `signals` ({len(c.signal_names)}): {signals}.

At every t_(k+1) = (k+1)·Td shift the line: y taps <- [y(t_k), y taps[:-1]],
u taps <- [u(t_(k+1)^-), u taps[:-1]].  History before t = 0: y(0) and u = 0.

## `controller_step(xc, y, eta, taps, law) -> (xc_next, u, signals, taps_next)`

Embedded use at period Td (always delayed mode): sample y, η at t_k, apply `u`
on [t_k, t_k+1), store `xc_next` and `taps_next` for the next call.
xc_next = {c.substeps} fixed RK4 step(s) over Td with the inputs held.

## State layout (`xc`)

| block | start | stop | size |
|---|---|---|---|
{layout_rows}

`V` is stored column-major (V[i, j] at offset i + {c.n_zeta}·j); the filter blocks
`psi_f`, `Psi_f`, `Tinv_g` hold deg T = {c.filters["Tinv"].order} state(s) per channel,
channel after channel (ψ_j, then Ψ[i, j] in column-major order, then g).
"""
