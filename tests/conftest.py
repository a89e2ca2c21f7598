"""Session fixtures and markers shared by the whole suite.

The ``slow`` marker (registered in pyproject.toml) marks the mutation, notebook, KYP-240 and
main-job tests and every other test over about 3 s: ``pytest -m "not slow"`` is the quick loop
(about 80 s); the README's command runs everything.

The fixtures hand out shared objects: a spec is frozen and a Design only caches what it computes
(``Design.certificate()`` returns a fresh copy), but ``spec.raw`` is a plain dict: copy it before
changing it.
"""

import pytest

import helpers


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


BACKGROUND = (helpers.NoCompilerVerification, helpers.NotebookRun)


def pytest_collection_finish(session):
    """Start the verification of the committed certificates without a C compiler and the run of the notebooks in
    the background as soon as a test that needs them is selected (:class:`helpers.Background`): they then overlap
    the tests instead of adding their minutes to them."""
    for job in BACKGROUND:
        if any(job.needed_by(item.nodeid) for item in session.items):
            job.start()
