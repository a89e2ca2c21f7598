"""TOML specs: the built-in examples, rejection of malformed content."""

import copy

import pytest
import tomllib
from helpers import example_spec
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import NmpnnError, SpecError
from nmpnn_design.model.examples import EXAMPLES, example_path, load_example, resolve_spec
from nmpnn_design.model.spec import load_spec


@pytest.fixture(scope="module")
def paper_raw():
    return tomllib.loads(example_path("paper").read_text())


def test_examples_load_with_the_papers_design_choices():
    spec = load_example("paper")
    assert spec.plant.r == 2 and spec.plant.n_eta == 1
    assert spec.internal.k == [-1.5] and spec.internal.k_c == -4.0
    ed = spec.error_dynamics
    assert (ed.N_L, ed.D_L) == ([18, 16, 12], [1, 7, 0])
    assert (ed.N_ad, ed.D_ad, ed.T) == ([50, 300, 300], [1, 30, 200], [0.5, 1])
    nn = spec.nn
    assert (nn.hidden, nn.n1, nn.Td, nn.gamma_w, nn.gamma_v, nn.gamma_phi, nn.epsilon) == \
        (20, 4, 0.01, 0.1, 0.1, 0.1, 0.9)
    assert spec.sets.full.names == ("z1", "z2", "eta", "u")
    assert str(spec.model.bhat) == "u"
    assert EXAMPLES[:3] == ("paper", "paper_affine", "paper_repaired")      # then the plant library
    assert "exp((-sq(z1)))" in str(load_example("paper_affine").plant.b)


def test_repaired_example_differs_from_the_paper_only_where_a_check_asks():
    paper, repaired = example_spec("paper"), example_spec("paper_repaired")
    assert repaired.internal.k_c == "auto" and repaired.error_dynamics.D_L == [1.0, 7.1, 0.7]
    assert repaired.sets.full.to_dict() == {"z1": [-0.5, 0.5], "z2": [-2.0, 2.0], "eta": [-0.25, 0.25],
                                            "u": [-5.0, 5.0]}
    assert repaired.nn.gamma_phi == 0.01
    assert str(repaired.plant.b) == str(paper.plant.b)
    assert repaired.error_dynamics.N_ad == paper.error_dynamics.N_ad
    assert repaired.error_dynamics.T == paper.error_dynamics.T


def test_resolve_spec_accepts_names_and_paths(tmp_path):
    assert resolve_spec("paper").name == "paper"
    path = tmp_path / "mine.toml"
    path.write_text(example_path("paper_affine").read_text())
    assert resolve_spec(str(path)).name == "paper_affine"


def mutate(raw, path, value):
    raw = copy.deepcopy(raw)
    node = raw
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return raw


DELETE = object()


@pytest.mark.parametrize("path, value, parameter, message", [
    (("plant", "bb"), "u", "plant.bb", "unknown key"),
    (("colour",), 1, "colour", "unknown key"),
    (("plant", "b"), "z2 + foo", "plant.b", "unknown symbol 'foo'"),
    (("plant", "b"), "z2 +", "plant.b", "position 4"),
    (("plant", "f_eta"), ["z1 + u"], "plant.f_eta[0]", "unknown symbol 'u'"),
    (("plant", "relative_degree"), 0, "plant.relative_degree", "positive integer"),
    (("plant", "F"), [[0.8]], "plant", "not both"),
    (("sets", "u"), DELETE, "sets.u", "Assumption 2 needs a bounded u-range"),
    (("sets", "z1"), [1, -1], "sets.z1", "exceeds"),
    (("sets", "eta"), [0, float("nan")], "sets.eta", "finite"),
    (("sets", "z2"), [0, float("inf")], "sets.z2", "finite"),
    (("model", "bhat"), "u + eta", "model.bhat", "unknown symbol 'eta'"),
    (("model", "bhat_inverse"), "2*v", "model.bhat_inverse", "not the inverse"),
    (("internal", "k"), "magic", "internal.k", "lqr"),
    (("internal", "k"), [1, 2], "internal.k", "shape"),
    (("internal", "k_c"), "big", "internal.k_c", "auto"),
    (("error_dynamics", "T"), [0, 0], "error_dynamics.T", "non-zero"),
    (("error_dynamics", "N_L"), "18 16 12", "error_dynamics.N_L", "list"),
    (("nn", "Td"), 0.0, "nn.Td", "positive"),
    (("nn", "gamma_w"), -0.1, "nn.gamma_w", "positive"),
    (("nn", "n1"), 2, "nn.n1", "r + 1"),
    (("nn", "feedthrough"), "magic", "nn.feedthrough", "one of"),
    (("nn", "hidden"), 2.5, "nn.hidden", "integer"),
    (("simulation", "x0", "zz"), 1.0, "simulation.x0.zz", "unknown key"),
    (("simulation", "law"), "L+R", "simulation.law", "one of"),
])
def test_malformed_specs_name_the_entry(paper_raw, path, value, parameter, message):
    with pytest.raises(SpecError) as info:
        load_spec(mutate(paper_raw, path, value))
    assert info.value.parameter == parameter
    assert message in str(info.value)


def test_linear_part_way_in(paper_raw):
    raw = copy.deepcopy(paper_raw)
    del raw["plant"]["f_eta"]
    raw["plant"].update(F=[[0.8]], g=[1.0], delta_eta="0.1*z1^2 + eta^2")
    spec = load_spec(raw)
    assert spec.plant.F.tolist() == [[0.8]] and not spec.plant.derived


def test_invalid_toml_and_missing_file(tmp_path):
    with pytest.raises(SpecError, match="TOML"):
        load_spec("[plant\nb = 1\n")
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(tmp_path / "absent.toml")


SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-3, 30), st.floats(allow_nan=True),
                    st.text(max_size=12), st.lists(st.floats(allow_nan=True), max_size=3))


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(section=st.sampled_from(["plant", "sets", "model", "internal", "error_dynamics", "nn",
                                "simulation"]),
       value=SCALARS, data=st.data())
def test_random_corruption_raises_only_package_errors(paper_raw, section, value, data):
    raw = copy.deepcopy(paper_raw)
    key = data.draw(st.sampled_from(sorted(raw[section]) + ["new_key"]))
    raw[section][key] = value
    try:
        load_spec(raw)
    except NmpnnError:
        pass
