"""The CLI skeleton and the main job."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from nmpnn_design import cli


def test_help_lists_every_subcommand(capsys):
    assert cli.main(["--help"]) == cli.EXIT_OK
    out = capsys.readouterr().out
    for name in ("design", "verify", "spr", "contraction", "simulate", "export", "example"):
        assert name in out


def test_console_script_runs():
    proc = subprocess.run([sys.executable, "-m", "nmpnn_design", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "nmpnn-design" in proc.stdout


def test_an_unexpected_exception_is_an_internal_error_with_its_own_code(monkeypatch, capsys):
    from nmpnn_design.cli.commands import spr

    def broken(args):
        raise RuntimeError("a bug")
    monkeypatch.setattr(spr, "run", broken)
    assert cli.main(["spr", "--num", "1", "--den", "1 1"]) == cli.EXIT_INTERNAL == 3
    err = capsys.readouterr().err
    assert "internal error" in err and "RuntimeError: a bug" in err and "report" in err
    assert "Traceback" not in err
    assert set(cli.EXIT_CODES) == {0, 1, 2, 3, 130}


def test_the_readme_exit_code_table_is_derived_from_exit_codes():
    readme = (Path(__file__).parent.parent / "README.md").read_text(encoding="utf-8")
    assert cli.exit_code_table() in readme
    assert [cli.EXIT_OK, cli.EXIT_WRONG, cli.EXIT_INPUT, cli.EXIT_INTERNAL, cli.EXIT_INTERRUPTED] == sorted(cli.EXIT_CODES)


def test_a_usage_error_is_one_line_with_code_2(capsys):
    assert cli.main(["simulate"]) == cli.EXIT_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulate" in err and "spec" in err and "Traceback" not in err
    assert cli.main(["frobnicate"]) == cli.EXIT_INPUT
    assert "invalid choice" in capsys.readouterr().err


def test_no_command_prints_help(capsys):
    assert cli.main([]) == 2
    assert "usage" in capsys.readouterr().out


def claims_of(path):
    return {c["key"]: c for c in json.loads(path.read_text())["claims"]}


@pytest.mark.slow
def test_example_paper_runs_the_main_job(tmp_path, capsys):
    # a short horizon and a 3x3 basin grid keep the test fast; the README's command uses 20 s, 20x20
    assert cli.main(["example", "paper", "--out", str(tmp_path), "--tf", "2", "--basin-points", "3",
                     "--integrator", "cvodes"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("NOT CERTIFIED: assumption3.contraction fails")    # the paper's design: (23) fails
    assert "Assumption 2" in out and "re-verified, every claim confirmed" in out
    assert "NOT CERTIFIED" in (tmp_path / "controller" / "README.md").read_text().split("## Files")[0]
    assert "Theorem 3" in out and "hypothesis" in out
    claims = claims_of(tmp_path / "paper_certificate.json")
    assert claims["assumption1.stabilizability"]["holds"] is True
    assert claims["assumption2.input_sign"]["holds"] is True
    assert claims["section42.spr"]["holds"] is False          # erratum 7
    assert claims["theorem1.kc"]["holds"] is False            # erratum 2
    for name in ("paper_fig2.png", "paper_basins.png", "paper_basins.json",
                 "controller/nmpnn_controller.c", "controller/controller.casadi"):
        assert (tmp_path / name).stat().st_size > 0, name
    basins = json.loads((tmp_path / "paper_basins.json").read_text())
    assert basins["n_initial_conditions"] == 9
    assert claims["theorem3.small_gain"]["holds"] is False
    assert claims["theorem3.small_gain"]["hypotheses"] == ["theorem1.isps", "theorem2.tracking"]
    assert cli.main(["verify", str(tmp_path / "paper_certificate.json")]) == 0


def test_example_rejects_a_bad_grid_before_any_work(tmp_path, capsys):
    assert cli.main(["example", "paper", "--out", str(tmp_path), "--basin-points", "0"]) == 2
    assert "--basin-points" in capsys.readouterr().err and not any(tmp_path.iterdir())


@pytest.mark.slow
def test_design_writes_a_certificate_that_verifies(tmp_path, capsys):
    path = tmp_path / "sub" / "cert.json"
    assert cli.main(["design", "paper_repaired", "-o", str(path)]) == 0
    assert "Theorem 2" in capsys.readouterr().out
    assert cli.main(["verify", str(path)]) == 0


@pytest.mark.slow
def test_example_paper_affine_reports_the_failing_assumption(tmp_path):
    assert cli.main(["example", "paper_affine", "--out", str(tmp_path), "--tf", "1", "--basin-points", "2",
                     "--integrator", "cvodes"]) == 0
    sign = claims_of(tmp_path / "paper_affine_certificate.json")["assumption2.input_sign"]
    assert sign["holds"] is False and sign["witness"]["z1"]["hex"] == "0x0.0p+0"


def test_spr_prints_the_passivity_indices_beside_the_verdict(capsys):
    """Issue 15 item 5: ν of Ḡ is the most negative Re Ḡ(jω), i.e. the SPR test's own witness on the paper."""
    import json

    assert cli.main(["spr", "paper", "--json", "-"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["passivity"]["nu"] == pytest.approx(data["spr"]["re_at_witness"], rel=1e-9)
    assert data["passivity"]["nu_omega"] == pytest.approx(data["spr"]["witness_omega"], rel=1e-6)
    assert cli.main(["spr", "paper"]) == 0
    assert "input-feedforward index nu" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["spr", "--num", "1 2", "--den", "1 4 3"], ["contraction", "paper"],
                                  ["simulate", "paper", "--law", "L", "--tf", "0.2"]])
def test_json_has_one_meaning_in_every_command(argv, tmp_path, capsys):
    """Issue 22, item 5: ``--json PATH|-`` everywhere: ``-`` makes standard output the JSON alone (the text goes to
    standard error), a PATH gets the same JSON while the text stays on standard output."""
    import json

    assert cli.main([*argv, "--json", "-"]) == 0
    captured = capsys.readouterr()
    to_stdout = json.loads(captured.out)
    assert captured.err.strip()                                   # the human-readable lines, on stderr
    path = tmp_path / "sub" / "out.json"
    assert cli.main([*argv, "--json", str(path)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() and not captured.out.lstrip().startswith("{")
    assert set(json.loads(path.read_text())) == set(to_stdout)


@pytest.mark.slow
def test_example_runs_the_main_job_on_a_spec_file(tmp_path, capsys):
    """Issue 26 item 1: ``example SPEC.toml`` is the main job on the user's own plant (the library's boost converter
    written to a file under another name), with the same outputs and exit code as for a built-in name; the
    files are named after the spec's name made safe for a file name."""
    from helpers import variant

    from nmpnn_design.model.spec import spec_to_toml

    raw = variant("boost_converter")
    raw["name"] = "my plant / v2"
    spec = tmp_path / "mine.toml"
    spec.write_text(spec_to_toml(raw), encoding="utf-8")
    out = tmp_path / "out"
    code = cli.main(["example", str(spec), "--out", str(out), "--tf", "1", "--basin-points", "2",
                     "--integrator", "cvodes", "--quiet"])
    text = capsys.readouterr().out
    assert code == (0 if "every claim confirmed" in text else 1)
    assert text.startswith(("CERTIFIED", "NOT CERTIFIED")) and "example my plant / v2" in text
    for name in ("my_plant_v2_certificate.json", "my_plant_v2_fig2.png", "my_plant_v2_basins.json",
                 "controller/nmpnn_controller.c"):
        assert (out / name).stat().st_size > 0, name
    assert cli.main(["verify", str(out / "my_plant_v2_certificate.json")]) == 0
    # a name that is neither an example nor a file: exit 2 naming SPEC, nothing written
    assert cli.main(["example", "no_such_plant", "--out", str(tmp_path / "none")]) == 2
    assert "no_such_plant" in capsys.readouterr().err and not (tmp_path / "none").exists()
