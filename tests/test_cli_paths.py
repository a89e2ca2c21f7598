"""Issue 15 items 1 and 8: every option and path of the CLI is checked before any work.

A bad option or path ends the command with exit code 2 and one line on stderr naming it, no
traceback, nothing printed on stdout and nothing created (the known failures found by a
tester each have a test; a property-based test feeds every kind of path and mutated numbers).

"No permission": this suite runs as root in its container, where a read-only directory is
still writable, so the unwritable locations tested are a path under an existing *file*
(``file/sub/out.json``: NotADirectoryError) and a path under ``/proc`` (no file can be
created there, even by root).
"""

import copy
import json
import re
import warnings
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design import cli
from nmpnn_design.core.errors import SpecError
from nmpnn_design.error_dynamics.spr.decision import spr_test
from nmpnn_design.model.examples import load_example
from nmpnn_design.model.spec import load_spec

PAPER_TOML = Path(__file__).parent.parent / "nmpnn_design" / "model" / "examples" / "paper.toml"
UNWRITABLE = "/proc/nmpnn-design-test/out.json"


def run(argv, capsys):
    """Exit code, stdout, stderr of one in-process call; a RuntimeWarning (numpy overflow...) fails."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_input_error(argv, capsys, *needles):
    """Exit code 2, nothing on stdout, one line on stderr containing every needle."""
    code, out, err = run(argv, capsys)
    assert code == cli.EXIT_INPUT, (argv, code, err)
    assert out == "" and "Traceback" not in err, (argv, out, err)
    assert len(err.strip().splitlines()) == 1 and err.startswith("nmpnn-design"), err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


@pytest.fixture(scope="module")
def zoo(tmp_path_factory):
    """Every kind of path, made once: a directory, a text file, a binary file, a latin-1 file,
    a symlink loop, and names under a missing directory and under a file."""
    root = tmp_path_factory.mktemp("zoo")
    (root / "dir").mkdir()
    (root / "file.txt").write_text("not = [a spec\n", encoding="utf-8")
    (root / "binary.toml").write_bytes(bytes(range(256)))
    (root / "latin1.toml").write_bytes('name = "café"\n'.encode("latin-1"))
    (root / "loop").symlink_to(root / "loop")
    return root


# -- the tester's known failures, one test each ------------------------------------------------
@pytest.mark.parametrize("name, byte", [("binary.toml", "0x80"), ("latin1.toml", "0xe9")])
def test_a_binary_or_latin1_spec_is_bad_input(zoo, capsys, name, byte):
    err = assert_input_error(["design", zoo / name, "-o", zoo / "never.json"], capsys,
                             "spec", "not UTF-8", byte)
    assert name in err and not (zoo / "never.json").exists()


@pytest.mark.parametrize("name", ["binary.toml", "latin1.toml"])
def test_a_binary_or_latin1_certificate_is_bad_input(zoo, capsys, name):
    assert_input_error(["verify", zoo / name], capsys, "certificate", name)


def spec_file(tmp_path, replace: str) -> Path:
    """paper.toml with its N_L line replaced (the file route of the loader)."""
    text = re.sub(r"^N_L = .*$", replace, PAPER_TOML.read_text(encoding="utf-8"), flags=re.M)
    assert replace in text
    path = tmp_path / "spec.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("value, needle", [("[1e308, 5, 1]", "magnitude"), ("[nan, 5, 1]", "finite"),
                                           ("[inf, 5, 1]", "finite"), ("[1e-300, 5, 1]", "magnitude")])
def test_out_of_range_coefficients_are_named_by_the_loader(tmp_path, capsys, value, needle):
    path = spec_file(tmp_path, f"N_L = {value}")
    err = assert_input_error(["spr", path], capsys, "error_dynamics.N_L", needle)
    assert "equal lengths" not in err
    raw = copy.deepcopy(load_example("paper").raw)
    raw["error_dynamics"]["N_L"] = json.loads(value.replace("nan", "NaN").replace("inf", "Infinity"))
    with pytest.raises(SpecError) as info:
        load_spec(raw)
    assert info.value.parameter == "error_dynamics.N_L" and needle in str(info.value)


def test_the_coefficient_range_is_inclusive_and_ragged_rows_are_still_named():
    raw = copy.deepcopy(load_example("paper").raw)
    raw["error_dynamics"]["N_L"] = [1e15, 5, 1e-15]          # the limits themselves are accepted
    assert load_spec(raw).error_dynamics.N_L == [1e15, 5.0, 1e-15]
    raw["internal"]["k_c"] = -1.5e15
    with pytest.raises(SpecError, match="at most 1e"):
        load_spec(raw)
    raw["internal"]["k_c"] = "auto"
    raw["internal"]["Q1"] = [[1.0], [2.0, 3.0]]
    with pytest.raises(SpecError, match="rows must have equal lengths") as info:
        load_spec(raw)
    assert info.value.parameter == "internal.Q1"


def test_design_into_a_directory_is_rejected(zoo, capsys):
    assert_input_error(["design", "paper", "-o", zoo / "dir"], capsys, "-o/--output", "is a directory")


@pytest.mark.parametrize("name", ["fig.xyz", "fig"])
def test_simulate_plot_needs_a_matplotlib_format(zoo, capsys, name):
    assert_input_error(["simulate", "paper", "--plot", zoo / name], capsys, "--plot", ".png", ".pdf")


@pytest.mark.parametrize("option", ["--json", "--csv", "--plot"])
@pytest.mark.parametrize("where", ["under-file", "proc", "loop"])
def test_simulate_outputs_where_no_file_can_be_made(zoo, capsys, option, where):
    target = {"under-file": zoo / "file.txt" / "sub" / "out.png", "proc": UNWRITABLE.replace(".json", ".png"),
              "loop": zoo / "loop" / "out.png"}[where]
    assert_input_error(["simulate", "paper", option, target], capsys, option)


@pytest.mark.slow
def test_simulate_creates_the_missing_parents_of_its_outputs(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    code, stdout, err = run(["simulate", "paper", "--law", "L", "--tf", "0.05", "--json", out / "s.json",
                             "--csv", out / "c" / "run"], capsys)
    assert code == 0, err
    assert json.loads((out / "s.json").read_text())["t_final"] == 0.05
    assert (out / "c" / "run_L.csv").read_text().startswith("t,")


@pytest.mark.parametrize("target, needle", [("file.txt", "not a directory"),
                                            ("file.txt/sub", "is not a directory"),
                                            (UNWRITABLE, "no file can be created")])
def test_export_out_must_be_a_directory_that_can_be_written(zoo, capsys, target, needle):
    path = target if target.startswith("/") else zoo / target
    assert_input_error(["export", "paper", "--out", path], capsys, "--out", needle)


def test_example_rejects_its_grid_while_parsing(tmp_path, capsys, monkeypatch):
    from nmpnn_design.cli.commands import example

    monkeypatch.setattr(example, "run_main_job", lambda *a, **k: pytest.fail("work started"))
    assert_input_error(["example", "paper", "--out", tmp_path / "o", "--basin-points", "0"], capsys,
                       "--basin-points", "≥ 2")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("option, value", [("--tf", "-1"), ("--tf", "nan"), ("--tf", "0"), ("--tf", "inf"),
                                           ("--rtol", "0"), ("--k-c", "1e308"), ("--k-c", "nan"),
                                           ("--k-c", "fast"), ("--x0", "z1=inf"), ("--x0", "z1")])
def test_simulate_rejects_bad_numbers_before_its_header(capsys, option, value):
    # the header "simulate paper: x0 = ..." is the first line of work: stdout stays empty
    assert_input_error(["simulate", "paper", f"{option}={value}"], capsys, option)


def test_simulate_rejects_an_unknown_state_before_its_header(capsys):
    assert_input_error(["simulate", "paper", "--x0", "w=1"], capsys, "--x0", "unknown state w", "z1")


# -- spr --num/--den: integers, decimals, exact rationals (item 8) -----------------------------
def spr_json(capsys, num, den):
    code, out, err = run(["spr", "--num", num, "--den", den, "--json", "-"], capsys)
    assert code == 0, err
    return json.loads(out)["spr"]


def test_spr_coefficients_are_integers_decimals_or_exact_rationals(capsys):
    res = spr_json(capsys, "1/3", "1 0.1 1/7")
    assert res["G"]["num_exact"] == ["1/3"] and res["G"]["den_exact"] == ["1", "1/10", "1/7"]
    reference = spr_test([Fraction(1, 3)], [1, Fraction(1, 10), Fraction(1, 7)])
    assert res["holds"] is reference.holds is False         # relative degree 2: never SPR
    assert spr_json(capsys, "2", "1,3")["holds"] is True      # 2/(s+3): SPR (Re > 0, Hurwitz)
    assert spr_json(capsys, "0.5", "1;-1/2")["holds"] is False  # pole at s = 1/2


@pytest.mark.parametrize("text, needle", [("1/0", "divides by zero"), ("abc", "not an integer"),
                                          ("inf", "not an integer"), ("nan", "not an integer"),
                                          ("1e308", "magnitude"), ("1/10**3", "not an integer"),
                                          (" ", "empty")])
def test_spr_rejects_bad_coefficients(capsys, text, needle):
    assert_input_error(["spr", f"--num={text}", "--den", "1 1"], capsys, "--num", needle)


# -- the property: every kind of path, mutated numbers -----------------------------------------
BAD_PATHS = ["dir", "file.txt/sub/out.json", "loop", UNWRITABLE, "", "nul\0byte", "binary.toml",
             "latin1.toml", "file.txt", "missing/sub/out.json"]
BAD_NUMBERS = ["-1", "0", "nan", "inf", "-inf", "1e400", "1e308", "abc", "", "1/0", "--"]
BAD_GAINS = [x for x in BAD_NUMBERS if x not in ("-1", "0")]          # k_c may be negative or 0


def paths(zoo):
    return st.sampled_from(BAD_PATHS).map(lambda p: p if p.startswith("/") or not p else str(zoo / p))


def commands(zoo):
    """argv (a tuple) in which at least one slot is a path or a number that is bad for it."""
    p, n = paths(zoo), st.sampled_from(BAD_NUMBERS) | st.text(max_size=8)
    valid_outputs = ("file.txt", "binary.toml", "latin1.toml", "missing/sub/out.json")
    out_file = p.filter(lambda s: not s.endswith(valid_outputs))
    prefix = out_file.filter(lambda s: not s.endswith(("dir", "loop")))     # dir_L.csv is fine
    spec = p | st.just("paper")
    return st.one_of(
        st.tuples(st.just("verify"), p),
        st.tuples(st.just("design"), spec, out_file.map(lambda s: f"--output={s}")),
        st.tuples(st.just("simulate"), st.just("paper"),
                  st.one_of(out_file.map(lambda s: f"--json={s}"), prefix.map(lambda s: f"--csv={s}"),
                            p.map(lambda s: f"--plot={s}"),
                            st.sampled_from(BAD_NUMBERS).map(lambda s: f"--tf={s}"),
                            st.sampled_from(BAD_GAINS).map(lambda s: f"--k-c={s}"))),
        st.tuples(st.just("spr"), n.map(lambda s: f"--num={s}/0"), n.map(lambda s: f"--den={s}")),
        st.tuples(st.just("spr"), spec.filter(lambda s: s != "paper"), p.map(lambda s: f"--plot={s}")),
        st.tuples(st.just("export"), st.just("paper"),
                  p.filter(lambda s: not s.endswith(("dir", "missing/sub/out.json"))).map(lambda s: f"--out={s}")),
        st.tuples(st.just("example"), st.just("paper"), st.sampled_from(["-3", "0", "1", "x", "2.5"])
                  .map(lambda s: f"--basin-points={s}"), p.map(lambda s: f"--out={s}")),
        st.tuples(st.just("contraction"), st.just("paper"),
                  st.sampled_from(BAD_NUMBERS).map(lambda s: f"--max-boxes={s}"), p.map(lambda s: f"--plot={s}")),
    )


def test_every_kind_of_path_and_bad_number_gives_a_documented_code(zoo, capsys):
    before = sorted(zoo.rglob("*"))

    @settings(max_examples=150, deadline=None, database=None)
    @given(argv=commands(zoo))
    def check(argv):
        capsys.readouterr()
        code, out, err = run(argv, capsys)
        assert code == cli.EXIT_INPUT and code in cli.EXIT_CODES, (argv, code, err)
        assert out == "" and "Traceback" not in err, (argv, err)
        assert len(err.strip().splitlines()) == 1 and err.startswith("nmpnn-design " + argv[0]), err

    check()
    assert sorted(zoo.rglob("*")) == before                  # nothing written, no parent created


def test_an_oversized_network_is_refused_before_anything_is_built(tmp_path, capsys):
    """Issue 15 item 2: ``hidden = 100000000`` then ``export`` used to grow to 20 GB; now the size estimate
    refuses it at once (exit 2, naming nn.hidden and the override flag), for every command that builds."""
    import time

    from nmpnn_design.model.examples import example_path

    text = example_path("paper_repaired").read_text().replace("hidden = 20", "hidden = 100000000")
    spec = tmp_path / "huge.toml"
    spec.write_text(text)
    for argv in (["export", str(spec), "--out", str(tmp_path / "out")], ["design", str(spec), "-o", str(tmp_path / "c.json")],
                 ["simulate", str(spec), "--tf", "1"]):
        start = time.perf_counter()
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert time.perf_counter() - start < 5 and "nn.hidden" in err and "--allow-large" in err, err
        assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_quiet_example_prints_no_progress(tmp_path, capsys):
    """``--quiet`` (alias ``--no-progress``): the results on stdout, nothing on stderr."""
    assert cli.main(["example", "paper", "--out", str(tmp_path), "--tf", "0.5", "--basin-points", "2",
                     "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "re-verified" in captured.out and captured.err == ""


def test_simulate_reports_a_run_that_ends_non_finite(capsys):
    """A loose tolerance lets a run end with a non-finite state: a result line, exit 0 (was exit 3, 'inf' formatted
    as a number)."""
    assert cli.main(["simulate", "paper", "--rtol", "2", "--tf", "5"]) == 0
    out = capsys.readouterr().out
    assert out.count("diverged") >= 3 and "internal error" not in out


# -- issue 27 item 7: outputs appear whole or not at all ---------------------------------------------------------
def test_a_full_disk_leaves_no_half_written_certificate_and_exits_2(tmp_path, monkeypatch, capsys):
    """The write fails half way (as on a full file system): the certificate is not there under its name, no
    temporary file is left, an existing older file is unchanged, and the CLI exits 2 naming the path."""
    import errno

    from nmpnn_design.core import files as _files

    real = Path.write_text

    def half(self, text, *args, **kwargs):
        real(self, text[: len(text) // 2], *args, **kwargs)
        raise OSError(errno.ENOSPC, "No space left on device", str(self))
    out = tmp_path / "cert.json"
    out.write_text("the previous certificate\n")
    monkeypatch.setattr(Path, "write_text", half)
    assert cli.main(["design", "paper_repaired", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "cert" in err and "Traceback" not in err
    monkeypatch.setattr(Path, "write_text", real)
    assert out.read_text() == "the previous certificate\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cert.json"]          # no temporary file left
    with pytest.raises(OSError):
        with _files.atomic_path(tmp_path / "x.png") as tmp:
            tmp.write_bytes(b"partial")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cert.json"]


def test_an_output_that_is_a_device_is_refused_before_any_work(capsys):
    assert cli.main(["design", "paper_repaired", "-o", "/dev/full"]) == 2
    assert "not a regular file" in capsys.readouterr().err


def test_atomic_files_keep_the_suffix_and_the_umask_mode(tmp_path):
    import os
    import stat

    from nmpnn_design.core import files as _files

    path = _files.write_text(tmp_path / "sub" / "a.json", "{}\n")
    assert path.read_text() == "{}\n"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    with _files.atomic_path(tmp_path / "b.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path and tmp.name.startswith(".b.")


@pytest.mark.slow
@pytest.mark.parametrize("stage", ["Assumption 3", "closed loop:"])
def test_ctrl_c_exits_130_with_one_line_and_no_partial_file(tmp_path, stage):
    """A real SIGINT during a design (in its interval-proof and in its closed-loop stage): exit 130, one line on
    stderr, no traceback, no certificate and no temporary file left.  (In the Assumption 3 stage the SIGINT was lost
    in 3 of 6 tries at b7f48e7 and once in CI at f16f040 — swallowed inside a native call; core.interrupt now
    records it, so the command ends interrupted wherever it was swallowed.)"""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "c.json"
    proc = subprocess.Popen([sys.executable, "-m", "nmpnn_design", "design", "paper_repaired", "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen, deadline = "", time.time() + 120
    while stage not in seen and time.time() < deadline:             # the design is in that stage
        chunk = os.read(proc.stderr.fileno(), 4096).decode(errors="replace")
        if not chunk:
            break
        seen += chunk
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    err = seen + err
    assert proc.returncode == 130, err[-2000:]
    lines = re.split(r"[\r\n]", err)             # (a progress bar may still redraw itself after the line)
    assert lines.count("nmpnn-design design: interrupted") == 1 and "Traceback" not in err, err[-2000:]
    assert not any(tmp_path.iterdir())


# -- issue 27 item 6: every size is priced before any work, the refusal names the parameter ----------------------
def _spec_file(tmp_path, section, key, value):
    from nmpnn_design.model.spec import spec_to_toml

    raw = copy.deepcopy(load_example("paper_repaired").raw)
    raw[section][key] = value
    path = tmp_path / f"{key}.toml"
    path.write_text(spec_to_toml(raw))
    return str(path)


@pytest.mark.parametrize("argv, parameter", [
    (lambda t: ["design", _spec_file(t, "simulation", "t_final", 1e9), "-o", str(t / "c.json")], "simulation.t_final"),
    (lambda t: ["design", _spec_file(t, "nn", "Td", 1e-7), "-o", str(t / "c.json")], "nn.Td"),
    (lambda t: ["simulate", "paper_repaired", "--tf", "1e9"], "t_final"),
    (lambda t: ["example", "paper_repaired", "--tf", "1e9", "--out", str(t / "out")], "t_final"),
    (lambda t: ["export", "paper_repaired", "--out", str(t / "out"), "--vectors", "100000000"], "vectors"),
    (lambda t: ["spr", "--num", "1", "--den", " ".join(["1"] * 602)], "--den"),
])
def test_a_job_above_the_size_limits_is_refused_before_any_work(argv, parameter, tmp_path, capsys):
    """``example --tf 1e9``, ``simulate --tf 1e9``, a spec with t_final = 1e9 or Td = 1e-7, ``export --vectors
    100000000`` and a 601st-degree denominator ran until killed (or left partial files); each is now refused with
    exit 2, one line naming the parameter, and nothing written."""
    args = argv(tmp_path)
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert f"{parameter}: " in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists() and not (tmp_path / "c.json").exists()


def test_the_api_refuses_a_degree_or_order_above_the_limit():
    import control
    import numpy as np

    from nmpnn_design.core.errors import InputError
    from nmpnn_design.core.validate import MAX_DEGREE
    from nmpnn_design.error_dynamics.polynomials import as_poly
    from nmpnn_design.error_dynamics.transfer import statespace_tf

    with pytest.raises(InputError) as info:
        spr_test([1.0], [1.0] * (MAX_DEGREE + 2))
    assert info.value.parameter == "G.den"
    n = MAX_DEGREE + 1                 # a realization of that order is converted exactly only when it must be
    with pytest.raises(InputError) as info:
        statespace_tf(control.ss(-np.eye(n), np.ones((n, 1)), np.ones((1, n)), 0.0))
    assert info.value.parameter == "A"
    assert spr_test(control.ss(-np.eye(n), np.ones((n, 1)), np.ones((1, n)), 0.0)).holds   # (decided on it directly)
    assert len(as_poly([1.0] * (MAX_DEGREE + 1), "p")) == MAX_DEGREE + 1             # degree 100 is accepted


def test_a_sigint_a_library_swallows_still_interrupts_the_command(tmp_path, monkeypatch, capsys):
    """A SIGINT turned into a library's own error (CasADi's interrupt check raises RuntimeError, which a handler may
    take for a solver failure) or swallowed outright: core.interrupt recorded it, so the command ends with 130, one
    line, and the certificate is not renamed into place."""
    import signal

    from nmpnn_design import cli
    from nmpnn_design.design import Design

    previous = signal.getsignal(signal.SIGINT)    # the default handler, or SIG_IGN in a job started with `&`

    def swallowed(self, path):                   # a library that catches the interrupt and carries on
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass
        from nmpnn_design.core.files import write_text

        return write_text(path, "{}")
    monkeypatch.setattr(Design, "write_certificate", swallowed)
    out = tmp_path / "c.json"
    assert cli.main(["design", "paper", "-o", str(out), "--quiet"]) == cli.EXIT_INTERRUPTED
    err = capsys.readouterr().err
    assert err.strip() == "nmpnn-design design: interrupted" and not out.exists() and not any(tmp_path.iterdir())
    assert signal.getsignal(signal.SIGINT) is previous                        # the previous handler is back
