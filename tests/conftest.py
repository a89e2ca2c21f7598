"""Session fixtures and markers shared by the whole suite.

The ``slow`` marker (registered in pyproject.toml) marks the mutation, notebook, KYP-240 and
main-job tests: ``pytest -m "not slow"`` is the quick loop; the README's command runs everything.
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
