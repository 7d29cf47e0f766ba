"""Every member of a result file, damaged one at a time (issue 36.5: ``adaptive_Ks`` of a wrong shape was accepted
while only ``adaptive_us`` was tested): a member of the wrong shape, or one holding NaN where a number is needed,
is refused naming that member, for the adaptive policy's members and the trajectory's alike."""

from __future__ import annotations

import numpy as np
import pytest

from rh_ddp.io import ResultFileError, result_arrays, result_from_arrays
from test_adaptive_policy import _tree_result
from test_scenario_tree import _pendulum


@pytest.fixture(scope="module")
def arrays():
    result = _tree_result(_pendulum())
    assert result.policy_kind == "adaptive"
    return result_arrays(result)


#: Members whose every entry must be finite (a policy's arrays and its costs).
FINITE = ("xs", "us", "Ks", "vertices", "vertex_xs", "adaptive_xs", "adaptive_us", "adaptive_Ks")
#: Members whose shape is fixed by the others (each checked against n, nu, nx, ndx, the leaves).
SHAPED = ("xs", "us", "Ks", "kappas", "vertex_costs", "vertex_xs", "adaptive_xs", "adaptive_us", "adaptive_Ks")


def _present(arrays, names):
    return [name for name in names if name in arrays and arrays[name].ndim > 0]


def test_the_undamaged_arrays_read(arrays):
    assert result_from_arrays(dict(arrays)).policy_kind == "adaptive"


@pytest.mark.parametrize("name", SHAPED)
def test_a_member_short_by_one_along_any_axis_is_refused_naming_it(arrays, name):
    assert name in arrays
    for axis in range(arrays[name].ndim):
        damaged = dict(arrays)
        damaged[name] = np.delete(arrays[name], -1, axis=axis)
        with pytest.raises(ResultFileError, match=name):
            result_from_arrays(damaged)


@pytest.mark.parametrize("name", FINITE)
def test_a_member_holding_nan_is_refused_naming_it(arrays, name):
    assert name in arrays
    damaged = dict(arrays)
    damaged[name] = arrays[name].astype(float).copy()
    damaged[name].flat[-1] = np.nan
    with pytest.raises(ResultFileError, match=name):
        result_from_arrays(damaged)


def test_a_floating_base_files_adaptive_members_are_checked_against_nx_and_ndx_apart(arrays):
    """On a floating base nx = ndx + 1 (the base's quaternion): the states (xs, vertex_xs, adaptive_xs) have nx
    columns and every gain (Ks, adaptive_Ks) ndx. The pendulum's file, its states given one more coordinate, reads;
    its adaptive gains or states with the other one's width are refused naming the member (a check that confused
    the two could not fail on a vector space, where nx = ndx)."""
    wide = dict(arrays)
    for name in ("xs", "vertex_xs", "adaptive_xs"):
        a = arrays[name]
        wide[name] = np.concatenate([a, np.ones(a.shape[:-1] + (1,))], axis=-1)
    nx, ndx = wide["xs"].shape[-1], wide["Ks"].shape[-1]
    assert nx == ndx + 1
    assert result_from_arrays(dict(wide)).adaptive_policy.Ks.shape[-1] == ndx
    as_states = dict(wide)
    as_states["adaptive_Ks"] = np.concatenate([wide["adaptive_Ks"], wide["adaptive_Ks"][..., :1]], axis=-1)  # nx wide
    with pytest.raises(ResultFileError, match=r"adaptive_Ks.*\(L, n, nu, ndx\)"):
        result_from_arrays(as_states)
    as_gains = dict(wide)
    as_gains["adaptive_xs"] = arrays["adaptive_xs"]  # ndx wide
    with pytest.raises(ResultFileError, match=r"adaptive_xs.*\(L, n\+1, nx\)"):
        result_from_arrays(as_gains)
