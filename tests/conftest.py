"""Session fixtures and markers shared by the whole suite.

The ``slow`` marker (registered in pyproject.toml) marks the mutation, notebook, KYP-240 and
main-job tests and every other test over about 3 s: ``pytest -m "not slow"`` is the quick loop
(about 80 s); the README's command runs everything.

The fixtures hand out shared objects: a spec is frozen and a Design only caches what it computes
(``Design.certificate()`` returns a fresh copy), but ``spec.raw`` is a plain dict: copy it before
changing it.
"""

import os

#: One BLAS/OpenMP thread for the tests and the background jobs they start (set before numpy is imported; a value
#: already in the environment is kept).  Measured on 2 cores, nothing else running: tests/test_library.py's main jobs
#: take 93 s (91 s of CPU) with one thread and 115 s (132 s of CPU) with OpenBLAS's default two (its threads cost
#: more than they save on matrices of a few hundred rows), and the background jobs need the second core.  (The
#: verdicts do not depend on it: tests/test_portability.py compares verifications with one and two stepper threads,
#: and the committed certificates were written with the default.)
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
for _name, _value in ONE_THREAD.items():
    os.environ.setdefault(_name, _value)

import helpers  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(scope="session", params=["paper", "paper_affine", "paper_repaired"])
def example_name(request):
    """Each built-in example in turn."""
    return request.param


@pytest.fixture(scope="session")
def paper_spec():
    return helpers.example_spec("paper")


@pytest.fixture(scope="session")
def repaired_spec():
    return helpers.example_spec("paper_repaired")


@pytest.fixture(scope="session")
def paper_design():
    return helpers.design("paper")


@pytest.fixture(scope="session")
def repaired_design():
    return helpers.design("paper_repaired")


BACKGROUND = (helpers.HereVerification, helpers.NoCompilerVerification, helpers.NotebookRun)


def pytest_collection_modifyitems(session, config, items):
    """The tests that wait for a background job run last (in their order), so that the job has the whole
    session to finish in."""
    waits = [any(job.needed_by(item.nodeid) for job in BACKGROUND) for item in items]
    items[:] = [item for item, w in zip(items, waits) if not w] + [item for item, w in zip(items, waits) if w]


def pytest_sessionfinish(session, exitstatus):
    """Background jobs end with the session that started them, finished or not (:meth:`helpers.Background.stop`)."""
    for job in BACKGROUND:
        job.stop()


def pytest_collection_finish(session):
    """Start the verifications of the committed certificates (here, and without a C compiler) and the run of the
    notebooks in the background as soon as a test that needs them is selected (:class:`helpers.Background`): they
    then overlap the tests instead of adding their minutes to them."""
    for job in BACKGROUND:
        if any(job.needed_by(item.nodeid) for item in session.items):
            job.start()
