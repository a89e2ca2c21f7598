"""Export: generated C compiled with -Wall -Werror and loaded back, the standalone C driver built
and run against the Python Functions, the MEX and S-function sources compiled against stand-in
headers (MATLAB/Simulink are not available: only that they compile is verified), .casadi in a
fresh process, test vectors in the Functions' order, README, and the ``export`` command."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import tomllib
from helpers import design, example_spec

from nmpnn_design.controller.build import build_controller
from nmpnn_design.controller.export import evaluate_named, export_controller, random_inputs
from nmpnn_design.core.errors import InputError
from nmpnn_design.model.examples import example_path
from nmpnn_design.model.spec import load_spec

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _reference():
    eta = ca.SX.sym("eta")
    return ca.Function("y_d", [eta], [-1.5 * eta])


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    spec = example_spec("paper")
    ctrl = build_controller(spec, reference=_reference())
    out = tmp_path_factory.mktemp("export")
    result = export_controller(ctrl, out, spec=spec, n_vectors=4)
    return spec, ctrl, result, out


@pytest.fixture(scope="module")
def library(exported):
    _, _, result, out = exported
    lib = out / "libnmpnn_controller.so"
    proc = subprocess.run(["gcc", "-Wall", "-Werror", "-O2", "-shared", "-fPIC", result.files["c_source"],
                           "-o", str(lib), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return lib


def test_an_export_into_a_relative_folder_writes_every_file_there(tmp_path, monkeypatch):
    """Regression: the README's main job (``--out nmpnn-out``, relative) failed in the C generation, which runs in
    a private folder inside the target (atomic outputs) after a chdir."""
    spec = example_spec("paper")
    ctrl = build_controller(spec, reference=_reference())
    monkeypatch.chdir(tmp_path)
    result = export_controller(ctrl, Path("rel") / "controller", spec=spec, n_vectors=1)
    written = sorted(p.name for p in (tmp_path / "rel" / "controller").iterdir())
    assert "nmpnn_controller.c" in written and not [n for n in written if n.startswith(".")]
    assert Path(result.files["c_source"]).exists()


def test_export_writes_every_artefact(exported):
    _, ctrl, result, out = exported
    names = {p.name for p in out.iterdir()}
    assert names == {"controller.casadi", "controller_step.casadi", "nmpnn_controller.c",
                     "nmpnn_controller.h", "interface.json", "test_vectors.json", "README.md",
                     "nmpnn_controller_main.c", "controller_in.txt", "controller_out.txt",
                     "controller_step_in.txt", "controller_step_out.txt", "nmpnn_controller_mex.c",
                     "nmpnn_controller_sfun.c", "nmpnn_controller_sfun.h", "sfun_controller.c",
                     "sfun_controller_step.c"}
    assert {Path(p).name for p in result.files.values()} == names
    assert result.c_functions == ("controller", "controller_step") and not result.skipped_c
    header = (out / "nmpnn_controller.h").read_text()
    assert "int controller(const casadi_real** arg" in header and "controller_step_work" in header
    interface = json.loads((out / "interface.json").read_text())
    assert interface["state_layout"]["V"] == [24, 164] and interface["n_xc"] == 326
    assert interface["functions"]["controller"]["inputs"] == \
        {"xc": 326, "y": 1, "eta": 1, "taps": 5, "u_now": 1, "law": 2}
    np.testing.assert_array_equal(interface["xc0"], ctrl.xc0)
    readme = (out / "README.md").read_text()
    for word in ("xc_dot", "taps_next", "| `Psi_f` | 185 | 325 | 140 |", "u(t_k^-)", "L+ad-R",
                 "./driver controller_step < controller_step_in.txt", "mex nmpnn_controller_mex.c",
                 "mex sfun_controller_step.c nmpnn_controller_sfun.c", "not run inside MATLAB"):
        assert word in readme
    assert result.to_dict()["n_vectors"] == 4


@pytest.mark.slow                                   # gcc -O2 of the whole controller (fixture library)
def test_compiled_c_equals_the_python_functions(exported, library):
    spec, ctrl, _, _ = exported
    rng = np.random.default_rng(42)
    ranges = {"y": (-1, 1), "eta": (-0.5, 0.5), "u": (-5, 5)}
    for name, fn in (("controller", ctrl.function), ("controller_step", ctrl.step_function)):
        ext = ca.external(name, str(library))
        assert tuple(ext.name_in()) == tuple(fn.name_in())
        assert tuple(ext.name_out()) == tuple(fn.name_out())
        for _ in range(20):
            inputs = random_inputs(ctrl, fn, rng, ranges)
            ref, got = evaluate_named(fn, inputs), evaluate_named(ext, inputs)
            for key in ref:
                np.testing.assert_allclose(got[key], ref[key], rtol=1e-12, atol=1e-14, err_msg=key)


def test_test_vectors_reproduce_the_python_functions(exported):
    _, ctrl, result, _ = exported
    data = json.loads(open(result.files["test_vectors"]).read())
    for name, fn in (("controller", ctrl.function), ("controller_step", ctrl.step_function)):
        assert len(data["functions"][name]) == 4
        assert list(fn.name_out()) != sorted(fn.name_out())    # CasADi's call(dict) returns sorted keys
        for case in data["functions"][name]:
            assert list(case["inputs"]) == list(fn.name_in())
            assert list(case["outputs"]) == list(fn.name_out())
            got = evaluate_named(fn, case["inputs"])
            for key, value in case["outputs"].items():
                np.testing.assert_array_equal(got[key], value)


def _run_driver(driver, name, path_in):
    with open(path_in) as stdin:
        return subprocess.run([str(driver), name], stdin=stdin, capture_output=True, text=True, timeout=60)


def test_standalone_c_driver_equals_the_python_functions(exported, tmp_path):
    _, ctrl, result, out = exported
    driver = tmp_path / "driver"
    proc = subprocess.run(["gcc", "-Wall", "-Werror", "-O0", result.files["driver_source"], "-o", str(driver),
                           "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rng = np.random.default_rng(7)
    for name, fn in (("controller", ctrl.function), ("controller_step", ctrl.step_function)):
        # the exported pair: the driver's stdout is the written _out.txt up to 1e-12
        proc = _run_driver(driver, name, result.files[f"{name}_in"])
        assert proc.returncode == 0, proc.stderr
        (tmp_path / f"{name}.txt").write_text(proc.stdout)
        got, ref = fn.generate_out(str(tmp_path / f"{name}.txt")), fn.generate_out(result.files[f"{name}_out"])
        for key, g, r in zip(fn.name_out(), got, ref):
            np.testing.assert_allclose(np.array(g), np.array(r), rtol=1e-12, atol=1e-14, err_msg=key)
        for k in range(3):                            # fresh inputs through generate_in
            inputs = random_inputs(ctrl, fn, rng)
            path_in = tmp_path / f"{name}_{k}_in.txt"
            fn.generate_in(str(path_in), [ca.DM(inputs[key]) for key in fn.name_in()])
            proc = _run_driver(driver, name, path_in)
            assert proc.returncode == 0, proc.stderr
            values = np.array(proc.stdout.split(), dtype=float)
            ref = evaluate_named(fn, inputs)
            np.testing.assert_allclose(values, np.concatenate(list(ref.values())), rtol=1e-12, atol=1e-14)
    assert _run_driver(driver, "nonexistent", result.files["controller_in"]).returncode == 1
    short = tmp_path / "short_in.txt"
    short.write_text("1.0\n2.0\n")                   # too few input nonzeros: scanf fails
    assert _run_driver(driver, "controller_step", short).returncode == 2


MEX_H = """/* Stand-in for MATLAB's mex.h: only what CasADi's MEX gateway uses. */
#include <stddef.h>
typedef struct mxArray_tag mxArray;
typedef size_t mwIndex;
typedef size_t mwSize;
typedef enum { mxREAL, mxCOMPLEX } mxComplexity;
int mxIsDouble(const mxArray* p);
int mxIsSparse(const mxArray* p);
mwSize mxGetNumberOfDimensions(const mxArray* p);
size_t mxGetM(const mxArray* p);
size_t mxGetN(const mxArray* p);
mwIndex* mxGetJc(const mxArray* p);
mwIndex* mxGetIr(const mxArray* p);
void* mxGetData(const mxArray* p);
int mxGetString(const mxArray* p, char* buf, mwSize buflen);
mxArray* mxCreateDoubleMatrix(mwSize m, mwSize n, mxComplexity flag);
mxArray* mxCreateSparse(mwSize m, mwSize n, mwSize nzmax, mxComplexity flag);
void mexErrMsgTxt(const char* msg);
void mexErrMsgIdAndTxt(const char* id, const char* fmt, ...);
"""

SIMSTRUC_H = """/* Stand-in for Simulink's simstruc.h: only what CasADi's S-functions use. */
#ifndef __SIMSTRUC__
#define __SIMSTRUC__
typedef double real_T;
typedef int int_T;
typedef struct SimStruct_tag SimStruct;
typedef const real_T* const* InputRealPtrsType;
#define INHERITED_SAMPLE_TIME (-1.0)
#define FIXED_IN_MINOR_STEP_OFFSET (1.0)
#define MDL_START_AND_MDL_PROCESS_PARAMS_OK 1
#define USE_DEFAULT_SIM_STATE 0
void ssSetNumSFcnParams(SimStruct* S, int_T n);
int_T ssGetNumSFcnParams(SimStruct* S);
int_T ssGetSFcnParamsCount(SimStruct* S);
void ssSetNumNonsampledZCs(SimStruct* S, int_T n);
int_T ssSetNumInputPorts(SimStruct* S, int_T n);
int_T ssSetNumOutputPorts(SimStruct* S, int_T n);
void ssSetInputPortWidth(SimStruct* S, int_T port, int_T width);
void ssSetInputPortMatrixDimensions(SimStruct* S, int_T port, int_T m, int_T n);
void ssSetInputPortDirectFeedThrough(SimStruct* S, int_T port, int_T flag);
void ssSetOutputPortWidth(SimStruct* S, int_T port, int_T width);
void ssSetOutputPortMatrixDimensions(SimStruct* S, int_T port, int_T m, int_T n);
void ssSetOutputPortOutputExprInRTW(SimStruct* S, int_T port, int_T flag);
void ssSetModelReferenceNormalModeSupport(SimStruct* S, int_T flag);
void ssSetNumSampleTimes(SimStruct* S, int_T n);
void ssSetSimStateCompliance(SimStruct* S, int_T flag);
void ssSetSampleTime(SimStruct* S, int_T i, double t);
void ssSetOffsetTime(SimStruct* S, int_T i, double t);
InputRealPtrsType ssGetInputPortRealSignalPtrs(SimStruct* S, int_T port);
real_T* ssGetOutputPortRealSignal(SimStruct* S, int_T port);
#endif
"""

# Stand-in for Simulink's cg_sfun.h (included by the S-function outside MATLAB): the method table,
# so that every generated mdl* method is referenced.
CG_SFUN_H = """struct sfun_methods {
  void (*initialize_sizes)(SimStruct*);
  void (*initialize_sample_times)(SimStruct*);
  void (*outputs)(SimStruct*, int_T);
  void (*terminate)(SimStruct*);
};
const struct sfun_methods sfun_table = {mdlInitializeSizes, mdlInitializeSampleTimes, mdlOutputs,
                                        mdlTerminate};
"""


def _syntax_check(source, include, *defines):
    return subprocess.run(["gcc", "-Wall", "-Werror", "-fsyntax-only", *defines, "-I", str(include),
                           str(source)], capture_output=True, text=True)


def test_mex_and_sfunction_sources_compile_against_stand_in_headers(exported, tmp_path):
    """Verified: gcc -Wall -Werror accepts the MEX gateway (with MATLAB_MEX_FILE) and the S-function
    sources against minimal mex.h / simstruc.h / cg_sfun.h; not verified: MATLAB's and Simulink's
    real headers, linking, running (neither is available)."""
    _, _, result, _ = exported
    stubs, broken = tmp_path / "stubs", tmp_path / "broken"
    stubs.mkdir(), broken.mkdir()
    (stubs / "mex.h").write_text(MEX_H)
    (stubs / "simstruc.h").write_text(SIMSTRUC_H)
    (stubs / "cg_sfun.h").write_text(CG_SFUN_H)
    mex = result.files["mex_source"]
    assert "void mexFunction(int resc, mxArray *resv[]" in Path(mex).read_text()
    proc = _syntax_check(mex, stubs, "-DMATLAB_MEX_FILE")
    assert proc.returncode == 0, proc.stderr
    for role in ("sfunction_source", "sfunction_controller", "sfunction_controller_step"):
        proc = _syntax_check(result.files[role], stubs)
        assert proc.returncode == 0, (role, proc.stderr)
    assert "#define S_FUNCTION_NAME sfun_controller_step" in Path(result.files["sfunction_controller_step"]).read_text()
    # the stand-ins are really used: without one declaration each, gcc refuses
    (broken / "mex.h").write_text(MEX_H.replace("mxArray* mxCreateDoubleMatrix", "mxArray* unused_name"))
    (broken / "simstruc.h").write_text(SIMSTRUC_H.replace("void ssSetNumSampleTimes", "void unused_name"))
    (broken / "cg_sfun.h").write_text(CG_SFUN_H)
    proc = _syntax_check(mex, broken, "-DMATLAB_MEX_FILE")
    assert proc.returncode != 0 and "mxCreateDoubleMatrix" in proc.stderr
    proc = _syntax_check(result.files["sfunction_controller_step"], broken)
    assert proc.returncode != 0 and "ssSetNumSampleTimes" in proc.stderr


def test_extra_c_targets_can_be_left_out(exported, tmp_path):
    _, ctrl, _, _ = exported
    result = export_controller(ctrl, tmp_path, n_vectors=1, driver=False, mex=False, sfunction=False)
    assert {p.name for p in tmp_path.iterdir()} == {
        "controller.casadi", "controller_step.casadi", "nmpnn_controller.c", "nmpnn_controller.h",
        "interface.json", "test_vectors.json", "README.md"}
    assert set(result.files) == {"controller", "controller_step", "c_source", "c_header", "interface",
                                 "test_vectors", "readme"}
    readme = (tmp_path / "README.md").read_text()
    assert "_main.c" not in readme and "_mex.c" not in readme and "sfun_" not in readme
    with pytest.raises(InputError) as exc:
        export_controller(ctrl, tmp_path, mex="yes")
    assert exc.value.parameter == "mex"


def test_casadi_files_load_in_a_fresh_process(exported):
    _, _, result, out = exported
    script = r"""
import json, sys
import casadi as ca, numpy as np
out, vectors = sys.argv[1], json.load(open(sys.argv[2]))
worst = 0.0
for name, cases in vectors["functions"].items():
    fn = ca.Function.load(f"{out}/{name}.casadi")
    for case in cases:
        res = fn.call({k: ca.DM(v) for k, v in case["inputs"].items()})
        for key, ref in case["outputs"].items():
            got = np.array(res[key], dtype=float).ravel(order="F")
            ref = np.asarray(ref)
            worst = max(worst, float(np.max(np.abs(got - ref) / np.maximum(np.abs(ref), 1e-300))))
print(json.dumps({"worst_rel": worst}))
"""
    proc = subprocess.run([sys.executable, "-c", script, str(out), result.files["test_vectors"]],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["worst_rel"] <= 1e-12


@pytest.mark.slow
def test_rootfinder_controller_exports_the_step_in_c(tmp_path):
    raw = tomllib.loads(example_path("paper").read_text())
    raw["model"] = {"bhat": "u + 0.2*u^3"}
    spec = load_spec(raw)
    ctrl = build_controller(spec, reference=_reference())
    result = export_controller(ctrl, tmp_path, spec=spec, n_vectors=2)
    assert result.c_functions == ("controller_step",) and "rootfinder" in result.skipped_c["controller"]
    assert "sfunction_controller" not in result.files and "controller_in" not in result.files
    assert "controller_step_in" in result.files and "sfunction_controller_step" in result.files
    lib = tmp_path / "lib.so"
    proc = subprocess.run(["gcc", "-Wall", "-Werror", "-O2", "-shared", "-fPIC",
                           result.files["c_source"], "-o", str(lib), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    ext = ca.external("controller_step", str(lib))
    inputs = random_inputs(ctrl, ctrl.step_function, np.random.default_rng(1))
    ref, got = evaluate_named(ctrl.step_function, inputs), evaluate_named(ext, inputs)
    for key in ref:
        np.testing.assert_allclose(got[key], ref[key], rtol=1e-12, atol=1e-14)
    loaded = ca.Function.load(result.files["controller"])   # the rootfinder one still serializes
    assert float(loaded.call(inputs | {"u_now": 0.0})["u"]) == \
        pytest.approx(float(ctrl.function.call(inputs | {"u_now": 0.0})["u"]), rel=1e-12)


def test_export_rejects_bad_arguments(tmp_path, exported):
    _, ctrl, _, _ = exported
    with pytest.raises(InputError) as exc:
        export_controller("not a controller", tmp_path)
    assert exc.value.parameter == "controller"
    with pytest.raises(InputError) as exc:
        export_controller(ctrl, tmp_path, n_vectors=0)
    assert exc.value.parameter == "n_vectors"


def test_export_command_on_a_builtin_example_and_a_file(tmp_path, capsys):
    from nmpnn_design import cli
    from nmpnn_design.cli.commands import export as command
    assert cli.main(["export", "paper_repaired", "--out", str(tmp_path / "a"), "--vectors", "1"]) == 0
    assert (tmp_path / "a" / "controller.casadi").exists()
    out = capsys.readouterr().out
    assert out.startswith("CERTIFIED") and "exported controller of 'paper_repaired'" in out
    spec_file = tmp_path / "mine.toml"
    spec_file.write_text(example_path("paper").read_text())
    assert cli.main(["export", str(spec_file), "--out", str(tmp_path / "b"), "--mode", "implicit",
                     "--vectors", "1", "--allow-uncertified"]) == 0
    assert json.loads((tmp_path / "b" / "interface.json").read_text())["mode"] == "implicit"
    assert cli.main(["export", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "c")]) == 2
    assert command.HELP


def test_an_uncertified_design_is_refused_unless_allowed_and_then_every_file_says_so(tmp_path, capsys):
    """Issue 28 item 1: the paper's own design fails (23) (and with it Theorem 2 and 3): ``export`` refuses it
    (exit 2, naming the failing claims and the flag); with ``--allow-uncertified`` the README, every C file and
    interface.json say NOT CERTIFIED with the claims that the certificate's conclusion lists as not holding."""
    from nmpnn_design import cli

    assert cli.main(["export", "paper", "--out", str(tmp_path / "refused"), "--vectors", "1"]) == 2
    err = capsys.readouterr().err
    assert "NOT CERTIFIED" in err and "assumption3.contraction fails" in err and "--allow-uncertified" in err
    assert not (tmp_path / "refused" / "controller.casadi").exists()
    with pytest.raises(InputError) as exc:
        design("paper").export(tmp_path / "api")
    assert exc.value.parameter == "allow_uncertified"
    out = tmp_path / "study"
    assert cli.main(["export", "paper", "--out", str(out), "--vectors", "1", "--allow-uncertified"]) == 0
    conclusion = design("paper").certificate()["conclusion"]
    expected = [k for part in ("hypotheses", "paper_conclusions") for word in ("fails", "undecided")
                for k in conclusion[part][word]]
    verdict = json.loads((out / "interface.json").read_text())["certification"]
    assert verdict["certified"] is False and sorted(f["key"] for f in verdict["failing"]) == sorted(expected)
    assert "assumption3.contraction" in expected
    readme = (out / "README.md").read_text()
    assert "**NOT CERTIFIED**" in readme.split("## Files")[0] and "`assumption3.contraction` fails" in readme
    for name in ("nmpnn_controller.c", "nmpnn_controller.h", "nmpnn_controller_mex.c", "nmpnn_controller_sfun.c"):
        assert (out / name).read_text().splitlines()[0].startswith("/* NOT CERTIFIED: assumption3.contraction"), name


def test_a_controller_exported_without_its_design_says_its_certification_is_unknown(tmp_path, exported):
    _, ctrl, _, _ = exported
    export_controller(ctrl, tmp_path, n_vectors=1, driver=False, mex=False, sfunction=False)
    assert json.loads((tmp_path / "interface.json").read_text())["certification"]["certified"] is None
    assert "CERTIFICATION UNKNOWN" in (tmp_path / "README.md").read_text()
    assert "CERTIFICATION UNKNOWN" in (tmp_path / "nmpnn_controller.c").read_text().splitlines()[0]
