"""The CLI skeleton and the main job."""

import json
import subprocess
import sys

import pytest

from nmpnn_design import cli


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for name in ("design", "verify", "spr", "contraction", "simulate", "export", "example"):
        assert name in out


def test_console_script_runs():
    proc = subprocess.run([sys.executable, "-m", "nmpnn_design.cli", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "nmpnn-design" in proc.stdout


def test_unbuilt_command_says_so_and_fails(monkeypatch, capsys):
    monkeypatch.setitem(cli.COMMANDS, "frobnicate", "a command nobody wrote")
    assert cli.main(["frobnicate", "x"]) == cli.NOT_BUILT
    assert "not built yet" in capsys.readouterr().err


def test_no_command_prints_help(capsys):
    assert cli.main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_example_paper_writes_a_report(tmp_path, capsys):
    assert cli.main(["example", "paper", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Assumption 2" in out
    report = json.loads((tmp_path / "paper_report.json").read_text())
    claims = {c["key"]: c for c in report["claims"]}
    assert claims["assumption1.stabilizability"]["holds"] is True
    assert claims["assumption2.input_sign"]["holds"] is True


def test_example_paper_affine_reports_the_failing_assumption(tmp_path):
    assert cli.main(["example", "paper_affine", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "paper_affine_report.json").read_text())
    sign = next(c for c in report["claims"] if c["key"] == "assumption2.input_sign")
    assert sign["holds"] is False and sign["details"]["witness"]["z1"] == 0.0
