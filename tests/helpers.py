"""Shared test helpers: cached designs of the built-in examples, and small plants and controllers
used by several test modules (no test module imports another)."""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from hypothesis import strategies as st

import nmpnn_design as nd
from nmpnn_design.model.expressions import FUNCTIONS
from nmpnn_design.model.plant import NormalFormPlant, NormalFormSymbols


@functools.lru_cache(maxsize=None)
def example_spec(name: str):
    """The parsed built-in example ``name`` (cached: specs are immutable; copy ``.raw`` before
    changing it)."""
    return nd.load_example(name)


@functools.lru_cache(maxsize=None)
def design(name: str) -> nd.Design:
    """One :class:`Design` per built-in example for the whole session."""
    return nd.Design(example_spec(name))


def certificate(name: str) -> dict:
    """A fresh copy of the certificate of ``design(name)`` (safe to mutate)."""
    return copy.deepcopy(design(name).certificate())


def variant(name: str, **changes) -> dict:
    """The raw spec of a built-in example with ``{"section.key": value}`` changes (None removes
    the key): a new plant for the tests, e.g. ``variant("paper_repaired", **{"plant.b": "z1*u"})``."""
    import tomllib

    from nmpnn_design.model.examples import example_path

    raw = tomllib.loads(example_path(name).read_text(encoding="utf-8"))
    for dotted, value in changes.items():
        section, key = dotted.split(".")
        if value is None:
            del raw[section][key]
        else:
            raw[section][key] = value
    return raw


# ---------------------------------------------------------------------------------------
# a linear plant and a stand-in controller with the attributes of docs/controller-interface.md
# (test_simulate, test_basins, test_verdict)
# ---------------------------------------------------------------------------------------
SIGNALS = ("e", "e_tilde", "y_d", "v", "u_L", "u_ad", "u_R", "norm_w", "norm_V", "phi")
LAW_VECTORS = {"L": (0.0, 0.0), "L+ad": (1.0, 0.0), "L+ad-R": (1.0, 1.0)}


@dataclass(frozen=True)
class StandInController:
    function: ca.Function
    xc0: np.ndarray
    mode: str
    Td: float
    n1: int
    r: int
    n_y_taps: int
    n_u_taps: int
    signal_names: tuple = SIGNALS
    state_layout: dict = field(default_factory=lambda: {"q": slice(0, 1)})

    def law_vector(self, name):
        return np.array(LAW_VECTORS[name])


@dataclass(frozen=True)
class LinearGains:
    """u_L = −(k_y y + k_q q + k_eta η), u_ad = c·taps + kappa·u(t), u_R = rho·y,
    q̇ = y − lam·q; u = u_L + a_ad u_ad − a_R u_R."""

    k_y: float = 9.0
    k_q: float = -0.2
    k_eta: float = 14.0
    lam: float = 0.5
    c: tuple = (0.3, -0.2, 0.1, -0.15, 0.05)  # tap gains; the first n_taps are used
    kappa: float = 0.25
    rho: float = 0.4


def linear_controller(mode="delayed", Td=0.01, n1=3, r=2, gains=LinearGains(), xc_dot=None):
    ny, nu = n1 - 1, n1 - r
    xc, y, eta = ca.SX.sym("xc", 1), ca.SX.sym("y"), ca.SX.sym("eta", 1)
    taps, u_now, law = ca.SX.sym("taps", ny + nu), ca.SX.sym("u_now"), ca.SX.sym("law", 2)
    u_t = u_now if mode == "implicit" else taps[ny]
    u_L = -(gains.k_y * y + gains.k_q * xc[0] + gains.k_eta * eta[0])
    u_ad = sum(gains.c[i] * taps[i] for i in range(ny + nu)) + gains.kappa * u_t
    u_R = gains.rho * y
    u = u_L + law[0] * u_ad - law[1] * u_R
    qdot = y - gains.lam * xc[0] if xc_dot is None else xc_dot(xc, y, eta)
    sig = ca.vertcat(-y, -y, 0, u, u_L, u_ad, u_R, ca.fabs(xc[0]), 0, 0)
    fn = ca.Function("controller", [xc, y, eta, taps, u_now, law], [ca.vertcat(qdot), u, sig],
                     ["xc", "y", "eta", "taps", "u_now", "law"], ["xc_dot", "u", "signals"])
    return StandInController(fn, np.zeros(1), mode, Td, n1, r, ny, nu)


PLANT = dict(a0=-1.0, a1=-3.0, c=0.4, F=0.8, g=1.0)


def linear_plant(**kw):
    p = dict(PLANT, **kw)
    s = NormalFormSymbols(2, 1)
    b = p["a0"] * s.z[0] + p["a1"] * s.z[1] + p["c"] * s.eta[0] + s.u
    return NormalFormPlant.from_linear_part(s, b, [[p["F"]]], [p["g"]], [0.0])


# ---------------------------------------------------------------------------------------
# expression strings from the parser grammar (test_interval, test_prover)
# ---------------------------------------------------------------------------------------
_numbers = st.one_of(
    st.integers(0, 9).map(str),
    st.floats(0.01, 20.0, allow_nan=False).map(lambda v: f"{v:.3g}"),
    st.just("pi"),
)
_leaves = st.one_of(st.sampled_from(["x", "y", "z"]), _numbers)
_exponents = st.sampled_from(["2", "3", "4", "-1", "-2", "0.5", "1.5", "-0.5", "y", "(x)", "0"])


def _extend(children):
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/"]), children)
        .map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(children, st.sampled_from(["^", "**"]), _exponents)
        .map(lambda t: f"({t[0]}){t[1]}{t[2]}"),
        children.map(lambda s: f"-{s}"),
        st.tuples(st.sampled_from(sorted(FUNCTIONS)), children).map(lambda t: f"{t[0]}({t[1]})"),
    )


#: Random expression strings in the variables x, y, z (hypothesis strategy).
EXPRESSIONS = st.recursive(_leaves, _extend, max_leaves=7)


# ---------------------------------------------------------------------------------------
# the committed certificates, verified here and on a machine without a C compiler (test_portability)
# ---------------------------------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]
#: Every committed certificate (the paper's, the library's, the tuned designs'): one definition for the tests.
COMMITTED_CERTIFICATES = tuple(sorted((ROOT / "certificates").rglob("*.json")))
#: The design notebooks (:class:`NotebookRun`).
NOTEBOOKS = tuple(sorted((ROOT / "notebooks").glob("*.ipynb")))


def verified_here(path) -> dict:
    """The verification of a committed certificate on this machine (compiler and stepper cache as they are):
    ``{"passed", "checks"}`` as ``VerificationReport.to_dict`` (:class:`HereVerification`, run once per session)."""
    code, by_path, stderr = _here_reports()
    if str(path) not in by_path:
        raise AssertionError(f"{path} was not verified (exit {code}):\n{stderr[-3000:]}")
    return by_path[str(path)]


@functools.lru_cache(maxsize=None)
def _here_reports() -> tuple:
    """(exit code, {certificate path: report}, stderr) of :class:`HereVerification`, read once."""
    code, results, stderr = HereVerification.result()
    return code, {entry["certificate"]: entry for entry in results}, stderr


class Background:
    """A job of the suite that runs in its own process beside the tests, started once per test session (conftest.py
    starts it as soon as a test that needs it is collected; :meth:`wait` starts it when nobody did), its exit code
    written to ``<folder>/exit`` when it ends; :meth:`wait` waits for the end.  Subclasses give ``name``,
    :attr:`needed_in` and :meth:`command` ``(argv, env)``."""

    name = ""
    #: Texts one of which is in the id of every test that needs the job.
    needed_in = ()
    _folder = None
    _process = None

    @classmethod
    def needed_by(cls, nodeid: str) -> bool:
        return any(text in nodeid for text in cls.needed_in)

    @classmethod
    def start(cls) -> str:
        """Start the job for this session (once); its folder."""
        import os
        import subprocess
        import tempfile

        if cls._folder is not None:
            return cls._folder
        folder = tempfile.mkdtemp(prefix=f"nmpnn-{cls.name}-")
        argv, env = cls.command(folder)
        log = open(os.path.join(folder, "stderr"), "w")
        script = '"$@"; echo $? > "$NMPNN_BACKGROUND_FOLDER/exit.tmp"; /bin/mv "$NMPNN_BACKGROUND_FOLDER/exit.tmp" ' \
                 '"$NMPNN_BACKGROUND_FOLDER/exit"'
        # a lower priority: the job fills the core the tests leave idle instead of competing for both (its BLAS
        # threads are limited with the tests', tests/conftest.py)
        cls._process = subprocess.Popen(["/bin/sh", "-c", script, "sh", *argv], stdout=subprocess.DEVNULL,
                                        stderr=log, env=dict(env, NMPNN_BACKGROUND_FOLDER=folder), cwd=folder,
                                        preexec_fn=lambda: os.nice(10), start_new_session=True)
        cls._folder = folder
        return folder

    @classmethod
    def stop(cls):
        """End the job if it still runs (its whole process group): a session that stops early (``-x``, Ctrl-C)
        must not leave verifications running for the next one to compete with."""
        import os
        import signal

        if cls._process is not None and cls._process.poll() is None:
            try:
                os.killpg(cls._process.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass

    @classmethod
    def wait(cls, timeout: float = 1800) -> tuple:
        """(exit code, folder) once the job has ended (started here if nobody started it)."""
        import os
        import time

        folder = cls.start()
        deadline = time.monotonic() + timeout
        while not os.path.exists(os.path.join(folder, "exit")):
            if time.monotonic() > deadline:
                raise AssertionError(f"the background job {cls.name} did not end within {timeout:g} s ({folder})")
            time.sleep(0.5)
        return int(open(os.path.join(folder, "exit")).read().strip()), folder


class CommittedVerification(Background):
    """``nmpnn-design verify`` of every committed certificate in one subprocess (a fresh process: nothing of the
    suite's is reused), its report written with ``--json``; subclasses give the environment (:meth:`environment`)."""

    @classmethod
    def environment(cls, folder: str) -> dict:
        raise NotImplementedError

    @classmethod
    def command(cls, folder: str) -> tuple:
        import os
        import sys

        return ([sys.executable, "-m", "nmpnn_design", "verify", *map(str, COMMITTED_CERTIFICATES),
                 "--json", os.path.join(folder, "report.json")], cls.environment(folder))

    @classmethod
    def result(cls, timeout: float = 1800) -> tuple:
        """(exit code, [per-certificate dicts], stderr text) of the run."""
        import json
        import os

        code, folder = cls.wait(timeout)
        report = os.path.join(folder, "report.json")
        results = json.loads(open(report).read()) if os.path.exists(report) else []
        return code, results, open(os.path.join(folder, "stderr")).read()


class HereVerification(CommittedVerification):
    """The verification on this machine as a user runs it: this process's environment (its compiler, its stepper
    cache)."""

    name = "here"
    needed_in = ("verifies_here", "test_committed_tuned_certificate", "without_a_compiler")

    @classmethod
    def environment(cls, folder: str) -> dict:
        import os

        return dict(os.environ)


class NoCompilerVerification(CommittedVerification):
    """The verification on a machine without a C compiler: ``PATH`` holds only this Python's directory, ``CC`` is
    unset and the stepper cache is a fresh empty folder (so no library compiled before can be loaded)."""

    name = "nocompiler"
    needed_in = ("without_a_compiler",)

    @classmethod
    def environment(cls, folder: str) -> dict:
        import os
        import sys

        env = {k: v for k, v in os.environ.items() if k not in ("CC", "NMPNN_DESIGN_CACHE")}
        env.update(PATH=os.path.dirname(sys.executable), NMPNN_DESIGN_CACHE=os.path.join(folder, "cache"))
        return env


#: Executes each notebook given on the command line into the folder given first (nbclient, headless).
_RUN_NOTEBOOKS = """
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

out = Path(sys.argv[1])
for name in sys.argv[2:]:
    path = Path(name)
    book = nbformat.read(path, as_version=4)
    NotebookClient(book, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    nbformat.write(book, out / path.name)
"""


class NotebookRun(Background):
    """Every design notebook executed once, headless (``MPLBACKEND=Agg``), in one subprocess whose notebooks write
    their certificates into a fresh folder (``NMPNN_CERT_DIR``)."""

    name = "notebooks"
    needed_in = ("test_notebooks.py::test_committed",)

    @classmethod
    def command(cls, folder: str) -> tuple:
        import os
        import sys

        for sub in ("executed", "certificates"):
            os.makedirs(os.path.join(folder, sub))
        env = dict(os.environ, NMPNN_CERT_DIR=os.path.join(folder, "certificates"), MPLBACKEND="Agg")
        return [sys.executable, "-c", _RUN_NOTEBOOKS, os.path.join(folder, "executed"), *map(str, NOTEBOOKS)], env

    @classmethod
    def result(cls, timeout: float = 1800) -> tuple:
        """(folder of the certificates the notebooks wrote, {notebook path: executed notebook}); raises with the
        log when a notebook failed."""
        import os

        import nbformat

        code, folder = cls.wait(timeout)
        if code != 0:
            raise AssertionError(f"a notebook failed (exit {code}):\n" + open(os.path.join(folder, "stderr")).read()[-5000:])
        books = {path: nbformat.read(os.path.join(folder, "executed", path.name), as_version=4) for path in NOTEBOOKS}
        return Path(folder) / "certificates", books


#: The memo the tests' verifications share (:func:`verify`): many forged variants of a few designs are verified in
#: one session, and a verification's memo holds recomputations from a spec and stored numbers only (never a number
#: read from a certificate), so sharing it changes no outcome (docs/architecture.md, "Claims, the Design session
#: and certificates").  Tests of the isolation itself, or that change the toolbox's functions while verifying, call
#: ``nd.verify_certificate`` (an empty memo) instead.
SHARED_MEMO = None


def verify(cert, **options):
    """``nd.verify_certificate(cert, **options)`` with the session's :data:`SHARED_MEMO`."""
    global SHARED_MEMO
    from nmpnn_design.core.memo import Memo

    if SHARED_MEMO is None:
        SHARED_MEMO = Memo(limit=4096)
    return nd.verify_certificate(cert, memo=SHARED_MEMO, **options)


def agreement(key, name, value=None) -> float:
    """The absolute agreement verify allows between a stored number (``value``, where the agreement is relative) and
    a recomputed one (0 where it demands equality): the closed-loop claims declare their own
    (:class:`LocalStabilityClaim`, :class:`LongRuns`)."""
    from nmpnn_design.claims.theorem3 import LocalStabilityClaim, LongRuns

    if key == LocalStabilityClaim.key:
        declared = dict(LocalStabilityClaim.ERROR_AGREEMENT, manifold_order=LocalStabilityClaim.ORDER_AGREEMENT,
                        phi_radius=LocalStabilityClaim.ALONG_AGREEMENT,
                        transverse_singular_value=LocalStabilityClaim.singular_value_agreement(value or 0.0))
        return declared.get(name, 0.0)
    if key == LongRuns.key and value is not None:       # (the library's Td: 10 ms)
        return LongRuns.agreement(name, float(value), Td=0.01)
    return 0.0
