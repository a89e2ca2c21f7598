"""Export: generated C compiled with -Wall -Werror and loaded back, .casadi in a fresh process,
test vectors, README, and the ``export`` command."""

import json
import shutil
import subprocess
import sys
import tomllib

import casadi as ca
import numpy as np
import pytest

from helpers import example_spec
from nmpnn_design.controller import build_controller
from nmpnn_design.errors import InputError
from nmpnn_design.examples import example_path
from nmpnn_design.export import evaluate_named, export_controller, random_inputs
from nmpnn_design.spec import load_spec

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


def test_export_writes_every_artefact(exported):
    _, ctrl, result, out = exported
    names = {p.name for p in out.iterdir()}
    assert {"controller.casadi", "controller_step.casadi", "nmpnn_controller.c",
            "nmpnn_controller.h", "interface.json", "test_vectors.json", "README.md"} <= names
    assert result.c_functions == ("controller", "controller_step") and not result.skipped_c
    header = (out / "nmpnn_controller.h").read_text()
    assert "int controller(const casadi_real** arg" in header and "controller_step_work" in header
    interface = json.loads((out / "interface.json").read_text())
    assert interface["state_layout"]["V"] == [24, 164] and interface["n_xc"] == 326
    assert interface["functions"]["controller"]["inputs"] == \
        {"xc": 326, "y": 1, "eta": 1, "taps": 5, "u_now": 1, "law": 2}
    np.testing.assert_array_equal(interface["xc0"], ctrl.xc0)
    readme = (out / "README.md").read_text()
    for word in ("xc_dot", "taps_next", "| `Psi_f` | 185 | 325 | 140 |", "u(t_k^-)", "L+ad-R"):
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
        for case in data["functions"][name]:
            got = evaluate_named(fn, case["inputs"])
            for key, value in case["outputs"].items():
                np.testing.assert_array_equal(got[key], value)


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
    from nmpnn_design.commands import export as command
    assert cli.main(["export", "paper", "--out", str(tmp_path / "a"), "--vectors", "1"]) == 0
    assert (tmp_path / "a" / "controller.casadi").exists()
    assert "exported controller of 'paper'" in capsys.readouterr().out
    spec_file = tmp_path / "mine.toml"
    spec_file.write_text(example_path("paper").read_text())
    assert cli.main(["export", str(spec_file), "--out", str(tmp_path / "b"), "--mode", "implicit",
                     "--vectors", "1"]) == 0
    assert json.loads((tmp_path / "b" / "interface.json").read_text())["mode"] == "implicit"
    assert cli.main(["export", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "c")]) == 2
    assert command.HELP
