"""Tests written against the survivors of the scheduled mutation run over the small modules of rh_ddp/
(docs/testing-mutation.md, "The scheduled run"): each pins down what the module's sentence or value means, where
the tests that executed the line did not depend on it."""

from __future__ import annotations

import numpy as np
import pytest

from rh_ddp.arrays import as_finite_array
from rh_ddp.errors import ShapeError


@pytest.mark.parametrize("shape, got, want", [
    ((None, 3), np.zeros((2, 2)), "x must have shape (any, 3), got (2, 2)."),
    ((2, None), np.zeros(3), "x must have shape (2, any), got (3,)."),
    ((4,), np.zeros((4, 1)), "x must have shape (4), got (4, 1)."),
])
def test_a_wrong_shape_is_named_with_any_for_a_free_size(shape, got, want):
    with pytest.raises(ShapeError) as caught:
        as_finite_array(got, shape, "x")
    assert str(caught.value) == want
