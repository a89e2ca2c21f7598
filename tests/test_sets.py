"""Boxes: validation and sampling helpers."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpnn_design.core.errors import InputError, NmpnnError
from nmpnn_design.core.sets import Box


def test_basic_box():
    box = Box.from_ranges({"z1": (-1, 2), "u": (0, 4)})
    assert box.dim == 2 and box.names == ("z1", "u")
    np.testing.assert_array_equal(box.center, [0.5, 2.0])
    assert box.range_of("u") == (0.0, 4.0)
    assert box.corners().shape == (4, 2)
    pts = box.sample(100, 0)
    assert box.contains(pts).all()
    assert not box.contains([[3.0, 1.0]]).any()
    grid = box.grid(4)
    assert (grid[:, 0] == 0.0).any()  # zero is always on the grid when inside the range


def test_select_and_product():
    a = Box.from_ranges({"z1": (-1, 1), "z2": (0, 1)})
    b = Box.from_ranges({"u": (-3, 3)})
    full = a.product(b)
    assert full.names == ("z1", "z2", "u")
    assert full.select(["u", "z1"]).to_dict() == {"u": [-3.0, 3.0], "z1": [-1.0, 1.0]}
    with pytest.raises(InputError):
        a.product(a)
    with pytest.raises(InputError, match="no axis"):
        a.index("eta")


@pytest.mark.parametrize("ranges, parameter", [
    ({"u": (1, 0)}, "u"),
    ({"u": (-math.inf, 1)}, "u"),
    ({"u": (0, math.nan)}, "upper"),
    ({"u": (0,)}, "u"),
    ({"u": "ab"}, "u"),
])
def test_invalid_ranges(ranges, parameter):
    with pytest.raises(InputError) as info:
        Box.from_ranges(ranges)
    assert info.value.parameter == parameter


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(allow_nan=True, allow_infinity=True)), max_size=4),
       st.integers(0, 5))
def test_random_bounds_raise_only_input_errors(bounds, n_names):
    names = tuple(f"x{i}" for i in range(n_names))
    try:
        box = Box(names, [b[0] for b in bounds], [b[1] for b in bounds])
    except NmpnnError:
        return
    assert np.all(np.isfinite(box.lower)) and np.all(box.lower <= box.upper)
