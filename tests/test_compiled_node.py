"""The compiled contact node (rh_ddp.compiled) against the Python path of ContactDynamics: the same steps and
Jacobians to 1e-12 at states off the plan with the feet off their anchors (Solo12's point feet, TALOS's soles in
LOCAL, free flight, velocity-level contacts, the walker's planar stance foot and a free-flyer walker on both feet),
the same errors for bad inputs, and the fallbacks: disabled by RH_DDP_NO_COMPILED, refused beside another Pinocchio
than the one it was compiled against, Solo8's redundant feet (rows chosen per call) left to the Python path. The
finite-difference checks of both paths are tests/test_legged.py's, tests/test_model_failures.py's,
tests/test_legged_planar.py's and tests/test_walker_model.py's (the ``contact_path`` fixture)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from rh_ddp import compiled
from rh_ddp.errors import ShapeError
from rh_ddp.legged import PLANAR_XZ, ContactDynamics, frame_id, load_robot
from rh_ddp.robots import two_link_walker as walker

FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
SOLES = ["left_sole_link", "right_sole_link"]
TOL = 1e-12

needs_compiled = pytest.mark.skipif(not compiled.available(), reason=compiled.status())


@pytest.fixture(scope="module")
def solo():
    return load_robot("solo12")


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos_legs")


@pytest.fixture(scope="module")
def planar_walker():
    return walker.robot()


@pytest.fixture(scope="module")
def floating_walker():
    """The walker's legs on a free-flyer hip, its hip sliders locked (tests/test_legged_planar.py's): nq = 9 ≠ nv."""
    model = pin.buildModelFromUrdf(walker.default_urdf_path(), pin.JointModelFreeFlyer())
    sliders = [model.getJointId(name) for name in ("hip_x", "hip_z")]
    return pin.buildReducedModel(model, sliders, pin.neutral(model))


def _planar_anchors(model, q, frames, offset):
    """World (x, z) anchors ``offset`` m off the frames' positions at q (along x and −z)."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return [data.oMf[frame_id(model, f)].translation[[0, 2]] + np.array([1.0, -1.0]) * offset for f in frames]


def _planar_modes(planar_walker, floating_walker):
    """The walker's stance modes and a free-flyer walker on both feet: (name, model, kwargs, configuration)."""
    model = planar_walker.model
    q = np.array([0.1, 0.95, 0.25, 0.5])
    stance = dict(contact_frames=[walker.STANCE_FOOT], actuation=list(walker.ACTUATED_JOINTS),
                  contact_type=PLANAR_XZ)
    yield ("walker stance, foot 1 cm off its anchor", model,
           dict(stance, anchors=_planar_anchors(model, q, [walker.STANCE_FOOT], 0.01)), q)
    yield "walker stance, velocity level", model, stance, q
    feet = [walker.STANCE_FOOT, walker.SWING_FOOT]
    q_ff = pin.integrate(floating_walker, pin.neutral(floating_walker),
                         0.4 * np.random.default_rng(5).standard_normal(floating_walker.nv))
    yield ("free-flyer walker, both feet anchored", floating_walker,
           dict(contact_frames=feet, contact_type=PLANAR_XZ, anchors=_planar_anchors(floating_walker, q_ff, feet, 0.01)),
           q_ff)


def _displaced(model, q, frames, offset):
    """The frames' placements moved by ``offset`` m and about ``offset`` rad: anchors the feet are off."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    shift = pin.SE3(pin.exp3(np.array([2.0, -3.0, 1.0]) * offset), np.array([1.0, -1.0, 0.5]) * offset)
    return [data.oMf[frame_id(model, f)] * shift for f in frames]


def _modes(solo, talos):
    """(name, model, kwargs of ContactDynamics, reference configuration)."""
    q_solo, q_talos = solo.reference("standing"), talos.reference("half_sitting")
    feet = [p.translation for p in _displaced(solo.model, q_solo, FEET, 0.02)]
    yield "solo12 four feet, anchored", solo.model, dict(contact_frames=FEET, anchors=feet), q_solo
    yield "solo12 two feet, velocity level", solo.model, dict(contact_frames=FEET[:2]), q_solo
    yield "solo12 free flight", solo.model, dict(contact_frames=()), q_solo
    soles = _displaced(talos.model, q_talos, SOLES, 0.02)
    yield "talos_legs soles, LOCAL, anchored", talos.model, dict(contact_frames=SOLES, anchors=soles,
                                                                 contact_type="6d"), q_talos


def _both(model, kwargs, monkeypatch):
    """The same mode on the compiled path and on the Python path (``kwargs`` may name the integrator)."""
    fast = ContactDynamics(model, dt=0.01, baumgarte_omega=20.0, **kwargs)
    with monkeypatch.context() as m:
        m.setattr(compiled, "_MODULE", None)
        slow = ContactDynamics(model, dt=0.01, baumgarte_omega=20.0, **kwargs)
    assert fast._node is not None and slow._node is None
    return fast, slow


def _points(model, q0, nu, n=4):
    rng = np.random.default_rng(3)
    for _ in range(n):
        q = pin.integrate(model, q0, 0.1 * rng.standard_normal(model.nv))
        yield np.concatenate([q, 0.5 * rng.standard_normal(model.nv)]), rng.standard_normal(nu)


def _close(a, b):
    return np.abs(a - b).max() <= TOL * max(1.0, np.abs(b).max())


def test_the_compiled_node_is_in_use_in_ci():
    """CI installs with a compiler beside the pin it builds against: there the node must have been built and
    taken, or every ``compiled`` case here and in the finite-difference tests would be skipped unseen."""
    if not os.environ.get("CI") or os.environ.get(compiled.DISABLE_VARIABLE, "") not in ("", "0"):
        pytest.skip("outside CI the compiled node is optional")
    assert compiled.available(), compiled.status()


def _assert_paths_agree(fast, slow, model, q0, name):
    """The same steps and Jacobians from both paths at states around q0."""
    for x, u in _points(model, q0, fast.nu):
        y_fast, y_slow = fast.step(x, u), slow.step(x, u)
        assert _close(y_fast, y_slow), name
        (fx, fu), (Fx, Fu) = fast.jacobians(x, u), slow.jacobians(x, u)
        assert fx.shape == Fx.shape and fu.shape == Fu.shape, name
        assert _close(fx, Fx) and _close(fu, Fu), name
        # the node keeps no state between calls that changes a result: the same call again, the same numbers
        assert np.array_equal(fast.step(x, u), y_fast) and np.array_equal(fast.jacobians(x, u)[0], fx), name


@needs_compiled
@pytest.mark.parametrize("integrator", ["semi_implicit", "euler"])
def test_compiled_and_python_paths_agree(solo, talos, monkeypatch, integrator):
    for name, model, kwargs, q0 in _modes(solo, talos):
        fast, slow = _both(model, kwargs | dict(integrator=integrator), monkeypatch)
        assert fast.integrator == slow.integrator == integrator
        _assert_paths_agree(fast, slow, model, q0, name)


@needs_compiled
@pytest.mark.parametrize("integrator", ["semi_implicit", "euler"])
def test_compiled_and_python_planar_paths_agree(planar_walker, floating_walker, monkeypatch, integrator):
    """The planar node (rh_ddp._contact_node.make_rows) against PointContactRows, off the anchors and at velocity
    level, then through the walker's own constructor."""
    for name, model, kwargs, q0 in _planar_modes(planar_walker, floating_walker):
        fast, slow = _both(model, kwargs | dict(integrator=integrator), monkeypatch)
        assert isinstance(fast._node, compiled.RowsNode) and not fast._rows.adaptive, name
        _assert_paths_agree(fast, slow, model, q0, name)
    fast = walker.stance_mode(anchor=(0.03, -0.01))
    with monkeypatch.context() as m:
        m.setattr(compiled, "_MODULE", None)
        slow = walker.stance_mode(anchor=(0.03, -0.01))
    assert isinstance(fast._node, compiled.RowsNode) and slow._node is None
    x, u = next(_points(planar_walker.model, np.array([0.0, 0.9, 0.3, 0.6]), 2))
    assert _close(fast.step(x, u), slow.step(x, u))
    assert all(_close(a, b) for a, b in zip(fast.jacobians(x, u), slow.jacobians(x, u)))


@needs_compiled
def test_planar_node_takes_the_python_checks(planar_walker, monkeypatch):
    """As for the constraint-dynamics node: converted inputs give the Python path's numbers, bad ones its errors."""
    model = planar_walker.model
    kwargs = dict(contact_frames=[walker.STANCE_FOOT], actuation=list(walker.ACTUATED_JOINTS),
                  contact_type=PLANAR_XZ, anchors=[(0.02, -0.01)])
    fast, slow = _both(model, kwargs, monkeypatch)
    x, u = next(_points(model, np.array([0.0, 0.9, 0.3, 0.6]), 2))
    for xx, uu in ((list(x), u), (x, np.stack([u, u], axis=1)[:, 0]), (x, np.round(5 * u).astype(int))):
        assert _close(fast.step(xx, uu), slow.step(xx, uu))
        assert _close(fast.jacobians(xx, uu)[0], slow.jacobians(xx, uu)[0])
    for bad_x, bad_u in ((x[None, :], u), (x, u[:-1]), (x, np.array([np.nan, 1.0])),
                         (np.where(np.arange(8) == 5, np.inf, x), u)):
        for method in ("step", "jacobians"):
            with pytest.raises(ShapeError) as fast_err:
                getattr(fast, method)(bad_x, bad_u)
            with pytest.raises(ShapeError) as slow_err:
                getattr(slow, method)(bad_x, bad_u)
            assert str(fast_err.value) == str(slow_err.value)


def test_redundant_point_contacts_stay_on_the_python_path():
    """Solo8's four feet: rows chosen at each configuration, which the compiled node does not do."""
    solo8 = load_robot("solo8")
    dyn = ContactDynamics(solo8.model, FEET, dt=0.01)
    assert dyn._rows is not None and dyn._rows.adaptive and dyn._node is None


def test_a_module_without_the_planar_node_leaves_planar_modes_in_python(monkeypatch):
    """An extension built from an older source (no make_rows) beside the right Pinocchio: the constraint-dynamics
    node may be used, the planar modes fall back to Python instead of failing."""
    class Old:
        PINOCCHIO_VERSION = pin.__version__

    monkeypatch.setattr(compiled, "_MODULE", Old())
    assert walker.stance_mode(anchor=(0.0, 0.0))._node is None


@needs_compiled
def test_make_rows_refuses_what_it_cannot_compute(planar_walker):
    module, model, B = compiled._MODULE, planar_walker.model, np.eye(planar_walker.model.nv)
    fid = frame_id(model, walker.STANCE_FOOT)
    for frames, axes, anchors, error in (([], [0, 2], None, ValueError), ([fid], [], None, ValueError),
                                         ([fid], [2, 0], None, ValueError), ([fid], [0, 3], None, ValueError),
                                         ([10 ** 6], [0, 2], None, ValueError),
                                         ([fid], [0, 2], np.zeros(2), ValueError)):
        with pytest.raises(error):
            module.make_rows(model, frames, axes, anchors, 1.0, 1.0, B, 0.01)
    with pytest.raises(TypeError):
        module.make_rows(object(), [fid], [0, 2], None, 1.0, 1.0, B, 0.01)


@needs_compiled
def test_results_are_fresh_arrays(solo):
    """Callers keep the arrays (a trajectory of Jacobians): every call returns new ones."""
    dyn = ContactDynamics.anchored_at(solo.model, FEET, np.concatenate([solo.reference("standing"), np.zeros(18)]))
    x, u = next(_points(solo.model, solo.reference("standing"), dyn.nu))
    a, b = dyn.step(x, u), dyn.step(x, u)
    (fa, _), (fb, _) = dyn.jacobians(x, u), dyn.jacobians(x, u)
    assert a is not b and fa is not fb and not np.shares_memory(a, b) and not np.shares_memory(fa, fb)


@needs_compiled
def test_other_inputs_take_the_python_checks(solo, monkeypatch):
    """Lists, integer or non-contiguous arrays are converted as on the Python path; wrong shapes and NaN raise the
    Python path's errors."""
    kwargs = dict(contact_frames=FEET, anchors=[p.translation for p in _displaced(
        solo.model, solo.reference("standing"), FEET, 0.01)])
    fast, slow = _both(solo.model, kwargs, monkeypatch)
    x, u = next(_points(solo.model, solo.reference("standing"), fast.nu))
    reference = slow.step(x, u)
    wide = np.stack([u, u], axis=1)
    for uu in (list(u), wide[:, 0], np.round(u).astype(int)):
        expected = slow.step(x, uu)
        assert _close(fast.step(x, uu), expected) and _close(fast.jacobians(x, uu)[1], slow.jacobians(x, uu)[1])
    assert _close(fast.step(list(x), u), reference)
    for bad_x, bad_u in ((x[None, :], u), (x, u[:-1]), (x, np.where(np.arange(12) == 3, np.nan, u)),
                         (np.where(np.arange(37) == 20, np.inf, x), u)):
        for method in ("step", "jacobians"):
            with pytest.raises(ShapeError) as fast_err:
                getattr(fast, method)(bad_x, bad_u)
            with pytest.raises(ShapeError) as slow_err:
                getattr(slow, method)(bad_x, bad_u)
            assert str(fast_err.value) == str(slow_err.value)


@needs_compiled
def test_refused_beside_another_pinocchio(monkeypatch):
    monkeypatch.setattr(pin, "__version__", "0.0.1")
    module, why = compiled._load()
    assert module is None and "compiled against Pinocchio" in why and "0.0.1 is installed" in why


def test_disabled_by_the_environment_variable(solo):
    """RH_DDP_NO_COMPILED=1: no node, the status says why, and the numbers are the Python path's."""
    x, u = next(_points(solo.model, solo.reference("standing"), 12))
    script = ("import sys, numpy as np; from rh_ddp import compiled; from rh_ddp.legged import ContactDynamics, "
              "load_robot; m = load_robot('solo12').model; x = np.array(sys.argv[1].split(','), float); "
              "u = np.array(sys.argv[2].split(','), float); d = ContactDynamics(m, ['FL_FOOT', 'FR_FOOT'], dt=0.01); "
              "print(compiled.available(), d._node is None); print(compiled.status()); "
              "print(','.join(repr(float(z)) for z in d.step(x, u)))")
    env = dict(os.environ, RH_DDP_NO_COMPILED="1")
    args = [",".join(repr(float(z)) for z in x), ",".join(repr(float(z)) for z in u)]
    out = subprocess.run([sys.executable, "-P", "-c", script, *args],
                         env=env, capture_output=True, text=True, check=True).stdout.splitlines()
    assert out[0] == "False True" and "disabled (RH_DDP_NO_COMPILED is set)" in out[1]
    here = ContactDynamics(solo.model, FEET[:2], dt=0.01).step(x, u)
    assert _close(np.array(out[2].split(","), dtype=float), here)


# -- the segment-wise calls: Jacobians along a segment, closed-loop rollouts ---------------------------------------
def _all_modes(solo, talos, planar_walker, floating_walker):
    yield from _modes(solo, talos)
    yield from _planar_modes(planar_walker, floating_walker)


def _trajectory(model, q0, nu, T, seed):
    """T states and controls off the plan, xs (T, nx), us (T, nu)."""
    rng = np.random.default_rng(seed)
    qs = [pin.integrate(model, q0, 0.1 * rng.standard_normal(model.nv)) for _ in range(T)]
    xs = np.stack([np.concatenate([q, 0.5 * rng.standard_normal(model.nv)]) for q in qs])
    return xs, rng.standard_normal((T, nu))


@needs_compiled
def test_jacobians_along_a_segment_are_the_per_node_jacobians(solo, talos, planar_walker, floating_walker,
                                                              monkeypatch):
    """One call for a whole segment gives each node's Jacobians, the compiled and the Python path's."""
    for name, model, kwargs, q0 in _all_modes(solo, talos, planar_walker, floating_walker):
        fast, slow = _both(model, kwargs, monkeypatch)
        xs, us = _trajectory(model, q0, fast.nu, 5, 11)
        f_x, f_u = fast.jacobians_along(xs, us)
        assert f_x.shape == (5, fast.state.ndx, fast.state.ndx) and f_u.shape == (5, fast.state.ndx, fast.nu)
        for k in range(5):
            per_x, per_u = fast.jacobians(xs[k], us[k])
            assert np.array_equal(f_x[k], per_x) and np.array_equal(f_u[k], per_u), name
            ref_x, ref_u = slow.jacobians(xs[k], us[k])
            assert _close(f_x[k], ref_x) and _close(f_u[k], ref_u), name
        # a row that is not finite: the Python path decides (here its loop gives that node NaN or raises)
        bad = xs.copy()
        bad[2, 0] = np.nan
        assert fast._node.jacobians_along(bad, us) is None, name


def _count_closed_loop_calls(monkeypatch) -> list:
    """Counts the calls of the compiled stance segment (``ContactDynamics.closed_loop``), which still runs: the
    list returned grows by one per call."""
    calls = []
    real = ContactDynamics.closed_loop

    def counting(self, *args):
        calls.append(1)
        return real(self, *args)

    monkeypatch.setattr(ContactDynamics, "closed_loop", counting)
    return calls


def _python_loop(dyn, X, U, lo, hi, xs, us, Ks, kappas, step, bounds):
    """rh_ddp.rollout.simulate's loop over nodes, for one mode: the reference of the compiled closed loop."""
    for k in range(lo, hi):
        x = X[:, k]
        u = us[k] + dyn.state.difference(xs[k], x) @ Ks[k].T
        if kappas is not None:
            u = u + step * kappas[k]
        if bounds is not None:
            u = np.clip(u, bounds[0][k], bounds[1][k])
        U[:, k] = u
        out = np.full_like(x, np.nan)
        ok = np.isfinite(x).all(axis=1) & np.isfinite(u).all(axis=1)
        out[ok] = np.stack([dyn.step(a, b) for a, b in zip(x[ok], u[ok])]) if ok.any() else out[ok]
        X[:, k + 1] = out


@needs_compiled
@pytest.mark.parametrize("bounded", [False, True])
def test_the_compiled_closed_loop_is_the_python_loop(solo, talos, planar_walker, floating_walker, bounded,
                                                     monkeypatch):
    """Three rollouts through a segment under a feedback law with a feed-forward step, on the manifold for the
    floating bases, one of them starting NaN (it stays NaN, as simulate's rows do), the bounds clipping."""
    from rh_ddp.rollout import Policy

    for name, model, kwargs, q0 in _all_modes(solo, talos, planar_walker, floating_walker):
        fast, slow = _both(model, kwargs, monkeypatch)
        n, lo, hi, nu, ndx = 6, 1, 5, fast.nu, fast.state.ndx
        xs, us = _trajectory(model, q0, nu, n + 1, 12)
        us = us[:n]
        rng = np.random.default_rng(13)
        policy = Policy(xs, us, 0.3 * rng.standard_normal((n, nu, ndx)))
        kappas = rng.standard_normal((n, nu))
        bounds = (np.full((n, nu), -0.8), np.full((n, nu), 0.8)) if bounded else None
        X = np.zeros((3, n + 1, fast.nx))
        X[:, lo] = xs[lo]
        X[1, lo] = fast.state.integrate(xs[lo], 0.05 * rng.standard_normal(ndx))
        X[2, lo, 0] = np.nan
        U = np.zeros((3, n, nu))
        X_ref, U_ref = X.copy(), U.copy()
        assert fast.closed_loop(X, U, lo, hi, policy, fast.state, kappas, 0.5, bounds), name
        _python_loop(slow, X_ref, U_ref, lo, hi, xs, us, policy.Ks, kappas, 0.5, bounds)
        assert np.isnan(X[2, lo + 1:hi + 1]).all() and np.isnan(U[2, lo:hi]).all(), name
        assert _close(X[:2], X_ref[:2]) and _close(U[:2], U_ref[:2]), name
        assert (X[:, hi + 1:] == 0).all() and (U[:, hi:] == 0).all() and (U[:, :lo] == 0).all(), name
        if bounded:
            assert np.abs(U[:2, lo:hi]).max() <= 0.8 and np.isclose(np.abs(U[:2, lo:hi]).max(), 0.8), name


@needs_compiled
def test_simulate_takes_the_compiled_loop_with_the_same_rollouts(monkeypatch):
    """rh_ddp.rollout.simulate on the walker's robust problem (two stance segments and the impact between them,
    every vertex): the compiled segments give the Python loop's trajectories and controls."""
    from rh_ddp.rollout import Policy, simulate

    problem = walker.make_walker_problem("paper", robust=True)
    rng = np.random.default_rng(14)
    base = Policy.open_loop(problem, 0.1 * rng.standard_normal((problem.horizon, problem.nu)))
    policy = Policy(base.xs, base.us, 0.5 * rng.standard_normal(base.Ks.shape))
    kappas = rng.standard_normal(base.us.shape)
    ds = np.array([[0.0] * problem.nd, [0.1] * problem.nd, [-0.1] * problem.nd])
    calls = _count_closed_loop_calls(monkeypatch)
    X, U = simulate(problem, policy, ds, kappas, 0.25)
    assert len(calls) == 2  # one call per stance segment
    monkeypatch.setattr(ContactDynamics, "closed_loop", lambda self, *args: False)
    X_ref, U_ref = simulate(problem, policy, ds, kappas, 0.25)
    assert _close(X, X_ref) and _close(U, U_ref)


@needs_compiled
def test_frame_heights_in_one_call_are_pinocchios(solo, planar_walker, monkeypatch):
    """The fall rules' frame heights over a stack of states: the compiled call against Pinocchio's
    framesForwardKinematics per state, NaN for a state that is not finite, on a free flyer and on the walker."""
    from rh_ddp.legged import frame_heights

    for model, frame, q0 in ((solo.model, "FL_FOOT", solo.reference("standing")),
                             (planar_walker.model, walker.HIP_FRAME, np.array([0.1, 0.95, 0.25, 0.5]))):
        xs, _ = _trajectory(model, q0, 1, 6, 15)
        xs = xs.reshape(2, 3, -1)
        xs[1, 2, -1] = np.inf
        heights = frame_heights(model, frame, xs)
        data = model.createData()
        expected = np.full((2, 3), np.nan)
        for i, j in np.ndindex(2, 3):
            if np.isfinite(xs[i, j]).all():
                pin.framesForwardKinematics(model, data, xs[i, j, :model.nq])
                expected[i, j] = data.oMf[model.getFrameId(frame)].translation[2]
        np.testing.assert_array_equal(heights, expected)
        monkeypatch.setattr(compiled, "_MODULE", None)
        np.testing.assert_array_equal(frame_heights(model, frame, xs), expected)  # the Python loop
        monkeypatch.undo()


@needs_compiled
def test_state_operations_over_stacks_are_pinocchios_row_by_row(solo, talos, monkeypatch):
    """MultibodyState's ⊖ and ⊕ over stacks (broadcast too) and the quadratic costs' derivatives along a trajectory,
    one compiled call each, against the Python loops over pin.difference, pin.integrate and pin.dDifference, on two
    floating bases far from the neutral configuration."""
    from rh_ddp.costs import _state_derivatives_along
    from rh_ddp.legged import MultibodyState

    for model, q0 in ((solo.model, solo.reference("standing")), (talos.model, talos.reference("half_sitting"))):
        state = MultibodyState(model)
        X0, _ = _trajectory(model, q0, 1, 6, 16)
        X1, _ = _trajectory(model, q0, 1, 6, 17)
        rng = np.random.default_rng(18)
        DX = 0.3 * rng.standard_normal((6, state.ndx))
        A = rng.standard_normal((state.ndx, state.ndx))
        W = A @ A.T
        W, x_ref = 0.5 * (W + W.T), X0[0]  # exactly symmetric, as the costs' weights are
        assert state.quadratic_derivatives_along(W, x_ref, X1) is not None  # the compiled call serves it
        assert state.quadratic_derivatives_along(W + np.triu(W, 1) * 1e-9, x_ref, X1) is None  # it needs W = W'
        fast = (state.difference(X0, X1), state.difference(x_ref, X1.reshape(2, 3, -1)), state.integrate(X0, DX),
                _state_derivatives_along(state, W, x_ref, X1))
        with monkeypatch.context() as m:
            m.setattr(compiled, "_MODULE", None)
            slow = (state.difference(X0, X1), state.difference(x_ref, X1.reshape(2, 3, -1)), state.integrate(X0, DX),
                    _state_derivatives_along(state, W, x_ref, X1))
        assert fast[1].shape == (2, 3, state.ndx)
        for a, b in zip(fast[:3], slow[:3]):
            assert a.shape == b.shape and _close(a, b)
        assert _close(fast[3][0], slow[3][0]) and _close(fast[3][1], slow[3][1])


def _python_projector(projector):
    """The same _ImpulseProjector on the Python path (a copy without its compiled node)."""
    import copy

    slow = copy.copy(projector)
    slow.node = None
    return slow


def _projector_cases(solo, planar_walker, floating_walker):
    """(label, _ImpulseProjector) on every path the compiled impact serves: planar impacts (one foot, both feet,
    the walker and the free-flyer walker, nq != nv) with and without held coordinates, and Solo12's 3-D feet (two,
    four) with held base coordinates, in world-aligned and in LOCAL axes."""
    from rh_ddp.legged.impact import _ImpulseProjector

    for label, model in (("walker", planar_walker.model), ("floating walker", floating_walker)):
        # (both feet and two held coordinates would over-constrain the planar walker: J alone has rank nv)
        for frames, kept in (([walker.SWING_FOOT], []), ([walker.SWING_FOOT], [0, 3]),
                             ([walker.SWING_FOOT, walker.STANCE_FOOT], [])):
            yield f"{label} {frames} kept {kept}", _ImpulseProjector(model, frames, PLANAR_XZ, None, kept)
    for frames in (FEET[:2], FEET):
        for reference in (pin.LOCAL_WORLD_ALIGNED, pin.LOCAL):
            yield f"solo12 {len(frames)} feet {reference}", _ImpulseProjector(solo.model, frames, "3d", reference,
                                                                              [0, 2, 4])


def _states(model, n=4, seed=21):
    rng = np.random.default_rng(seed)
    q0 = np.array([0.1, 0.95, 0.25, 0.5]) if model.nq == 4 else pin.neutral(model)
    for _ in range(n):
        yield pin.integrate(model, q0, 0.3 * rng.standard_normal(model.nv)), rng.standard_normal(model.nv)


@needs_compiled
def test_the_compiled_impact_is_the_python_impact(solo, planar_walker, floating_walker):
    """ImpactNode (one compiled call) against the Python path of each _ImpulseProjector it serves: the projection's
    v⁺, ∂v⁺/∂q and ∂v⁺/∂w, the velocity alone, and for the impact itself Π's, the same numbers to rounding; the
    same call again, the same numbers; K v⁺ = K w and J v⁺ = 0; not-finite or wrongly typed inputs computed by
    nothing (None: the caller takes the Python path, which raises its error)."""
    served = 0
    for label, projector in _projector_cases(solo, planar_walker, floating_walker):
        if projector.node is None:
            assert "solo12" in label and not projector.kept, label  # a plain 3-D impact: Pinocchio's own
            continue
        served += 1
        slow = _python_projector(projector)
        compared = 0
        for q, w in _states(projector.model):
            J = projector.backend.rows.jacobian(q) if projector.backend.rows is not None else np.vstack(
                [pin.computeFrameJacobian(projector.model, projector.model.createData(), q,
                                          frame_id(projector.model, f), pin.LOCAL_WORLD_ALIGNED)[:3]
                 for f in projector.frames])
            if np.linalg.svd(J, compute_uv=False).min() < 0.05:  # near a kinematic singularity the two LU solves
                continue                                          # agree only to the KKT system's conditioning
            compared += 1
            fast, ref = projector.project(q, w), slow.project(q, w)
            assert all(_close(a, b) for a, b in zip(fast, ref)), label
            assert np.array_equal(projector.project(q, w, derivatives=False)[0], projector.node.velocity(q, w))
            assert _close(projector.project(q, w, derivatives=False)[0], fast[0]), label
            assert all(np.array_equal(a, b) for a, b in zip(projector.node.project(q, w), fast)), label
            if projector.kept:
                np.testing.assert_allclose(fast[0][projector.kept], w[projector.kept], atol=1e-12)
            else:
                assert all(_close(a, b) for a, b in zip(projector.impulse(q, w), slow.impulse(q, w))), label
                assert _close(projector.velocity(q, w), slow.velocity(q, w)), label
            assert np.abs(J @ fast[0]).max() < 1e-10, label
        assert compared >= 2, label
    assert served == 10
    bad = q.copy()
    bad[0] = np.nan
    node = projector.node
    assert node.project(bad, w) is None and node.velocity(q, w[:-1]) is None
    assert node.project(q.astype(np.float32), w) is None


@needs_compiled
def test_make_impact_refuses_what_it_cannot_compute(planar_walker):
    module, model = compiled._MODULE, planar_walker.model
    fid = frame_id(model, walker.STANCE_FOOT)
    for frames, axes, kept in (([], [0, 2], []), ([fid], [], []), ([fid], [2, 0], []), ([10 ** 6], [0, 2], []),
                               ([fid], [0, 2], [3, 1]), ([fid], [0, 2], [model.nv]), ([fid], [0, 2], [-1])):
        with pytest.raises(ValueError):
            module.make_impact(model, frames, axes, kept)
    with pytest.raises(TypeError):
        module.make_impact(object(), [fid], [0, 2], [])


@needs_compiled
def test_the_resets_take_the_compiled_impact_with_the_same_numbers(solo, monkeypatch):
    """The walker's heel strike (impact, relabelling, disturbance, the "keep" projection) and a Solo12 touchdown
    (4 feet, its base's velocity disturbed and kept): ImpactReset's apply and jacobians on the compiled impact and
    on the Python path agree at off-nominal states and disturbances; the compiled one is what the reset uses where
    the node is in use, and a module without it leaves the Python path."""
    from rh_ddp.legged import ImpactReset, VelocityDisturbance

    solo_reset = lambda: ImpactReset(solo.model, FEET, VelocityDisturbance(coordinates=[0, 2], kinds="scale",
                                                                           nominal=1.0))
    rng = np.random.default_rng(22)
    for make, q0 in ((walker.impact_reset, np.array([0.1, 0.95, 0.25, 0.5])), (solo_reset, solo.reference("standing"))):
        fast, slow = make(), make()
        slow._impact, slow._project = _python_projector(slow._impact), _python_projector(slow._project)
        model = fast.model
        for _ in range(3):
            q = pin.integrate(model, q0, 0.2 * rng.standard_normal(model.nv))
            x, d = np.concatenate([q, rng.standard_normal(model.nv)]), 0.2 * rng.uniform(-1, 1, fast.nd)
            a, b = (fast.apply(x, d), *fast.jacobians(x, d)), (slow.apply(x, d), *slow.jacobians(x, d))
            assert all(_close(p, s) for p, s in zip(a, b))
        assert isinstance(fast._project.node, compiled.ImpactNode)
    assert isinstance(walker.impact_reset()._impact.node, compiled.ImpactNode)

    class Old:  # an extension built from a source without the impact
        PINOCCHIO_VERSION = pin.__version__
        INTEGRATORS = "euler semi_implicit"

    monkeypatch.setattr(compiled, "_MODULE", Old())
    old = walker.impact_reset()
    assert old._impact.node is None and old._project.node is None
    monkeypatch.undo()
    x = np.concatenate([np.array([0.1, 0.95, 0.25, 0.5]), rng.standard_normal(4)])
    assert _close(old.apply(x, np.zeros(2)), walker.impact_reset().apply(x, np.zeros(2)))


def test_a_singular_projection_is_nan_on_both_paths(planar_walker):
    """Holding the hip's vertical speed and θ̇2 while the stance foot is planted: with the stance leg straight down
    (θ1 = 0) the foot's contact rows fix the hip's vertical speed at zero, so they and the held coordinates are
    dependent, the KKT system exactly singular. The projection, its derivatives
    and so the reset are NaN there, which the rollout reports and the line search rejects, on the compiled path and
    on the Python one (which raised numpy's LinAlgError from inside a line search before)."""
    from rh_ddp.legged.impact import _ImpulseProjector

    projector = _ImpulseProjector(planar_walker.model, [walker.STANCE_FOOT], PLANAR_XZ, None, [1, 3])
    paths = [_python_projector(projector)] + ([projector] if projector.node is not None else [])
    q, w = np.array([0.0, 1.0, 0.0, 0.0]), np.ones(4)
    for path in paths:
        assert np.isnan(path.project(q, w, derivatives=False)[0]).all()
        assert all(np.isnan(a).all() for a in path.project(q, w))
        q_ok = np.array([0.0, 1.0, 0.3, 0.0])  # the leg inclined: regular, and the held coordinates held
        regular = path.project(q_ok, w)
        assert all(np.isfinite(a).all() for a in regular) and np.allclose(regular[0][[1, 3]], 1.0)


@needs_compiled
@pytest.mark.parametrize("robot", ["walker", "solo12"])
def test_the_adaptive_policy_rolls_out_in_compiled_segments_with_the_same_rollouts(robot, monkeypatch):
    """rh_ddp.rollout.simulate under an ImpactAdaptivePolicy (four leaves that share their law before the uncertain
    impact and differ after it): the compiled segment calls (one for all rows before the impact, one per row after
    it, each under its blend) give the node-by-node loop's trajectories and controls, at vertices, inside D and
    outside it, with a line-search step and with torque bounds; on the planar walker and on Solo12's trot."""
    from rh_ddp.adaptive_policy import ImpactAdaptivePolicy
    from rh_ddp.config import load_config
    from rh_ddp.problem import ControlBounds
    from rh_ddp.rollout import Policy, simulate

    if robot == "walker":
        problem = walker.make_walker_problem("paper", robust=True)
    else:
        problem = load_config("examples/zoo/solo12_trot.toml").problem
    rng = np.random.default_rng(23)
    base = Policy.open_loop(problem, 0.05 * rng.standard_normal((problem.horizon, problem.nu)))
    seg = problem.disturbed_resets[0]
    m, vertices = seg.lo, seg.node.disturbances.vertices
    leaves = len(vertices)
    xs, us = np.repeat(base.xs[None], leaves, axis=0), np.repeat(base.us[None], leaves, axis=0)
    Ks = np.repeat(0.1 * rng.standard_normal(base.Ks.shape)[None], leaves, axis=0)
    after = slice(m + 1, None)
    xs[:, after] = problem.state.integrate(xs[:, after], 0.01 * rng.standard_normal(xs[:, after].shape[:2]
                                                                                     + (problem.ndx,)))
    us[:, m + 1:] += 0.05 * rng.standard_normal(us[:, m + 1:].shape)
    Ks[:, m + 1:] += 0.05 * rng.standard_normal(Ks[:, m + 1:].shape)
    adaptive = ImpactAdaptivePolicy(xs, us, Ks, [m], [vertices])
    ds = np.vstack([vertices, 0.5 * vertices[:2], np.zeros(vertices.shape[1]), 1.5 * vertices[-1:]])
    kappas = 0.1 * rng.standard_normal(base.us.shape)
    for bounded in (False, True):
        if bounded:
            limit = 0.5 * np.abs(us).max()
            problem = problem.with_control_bounds(ControlBounds(-limit * np.ones(problem.nu),
                                                                limit * np.ones(problem.nu)))
        calls = _count_closed_loop_calls(monkeypatch)
        X, U = simulate(problem, adaptive, ds, kappas, 0.25)
        stance = sum(1 for s in problem.segments if s.node.has_control)
        before = sum(1 for s in problem.segments if s.node.has_control and s.lo < m)
        assert len(calls) == before + (stance - before) * len(ds)  # all rows once before, one per row after
        monkeypatch.setattr(ImpactAdaptivePolicy, "closed_loop", lambda self, *args: False)
        X_ref, U_ref = simulate(problem, adaptive, ds, kappas, 0.25)
        monkeypatch.undo()
        # the same to rounding, which a random law on the trot amplifies tenfold a node: compared through five nodes
        # after its impact
        end = problem.horizon if robot == "walker" else m + 6
        assert np.isfinite(X[:len(vertices), :end + 1]).all()  # (a row outside D may diverge: on both paths)
        np.testing.assert_allclose(X[:, :end + 1], X_ref[:, :end + 1], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(U[:, :end], U_ref[:, :end], rtol=1e-9, atol=1e-9)


@needs_compiled
def test_the_compiled_closed_loop_refuses_each_input_it_cannot_read_and_does_nothing(solo, talos, planar_walker,
                                                                                     floating_walker, monkeypatch):
    """Each of the law's inputs (xs, us, Ks, kappas and both bounds) in turn not float64 C-contiguous: the node's
    call returns False, having written nothing into X and U (the caller then loops in Python); the same inputs
    as they should be: True."""
    for name, model, kwargs, q0 in _all_modes(solo, talos, planar_walker, floating_walker):
        fast, _ = _both(model, kwargs, monkeypatch)
        n, lo, hi, nu, ndx = 4, 0, 4, fast.nu, fast.state.ndx
        xs, us = _trajectory(model, q0, nu, n + 1, 5)
        rng = np.random.default_rng(17)
        inputs = {"xs": xs, "us": np.ascontiguousarray(us[:n]), "Ks": 0.1 * rng.standard_normal((n, nu, ndx)),
                  "kappas": rng.standard_normal((n, nu)), "lower": np.full((n, nu), -1.0),
                  "upper": np.full((n, nu), 1.0)}

        def call(**changed):
            a = {**inputs, **changed}
            X = np.zeros((2, n + 1, fast.nx))
            X[:, lo] = xs[lo]
            U = np.zeros((2, n, nu))
            before = X.copy()
            done = fast._node.closed_loop(X, U, lo, hi, a["xs"], a["us"], a["Ks"], a["kappas"], 0.5,
                                          (a["lower"], a["upper"]))
            return done, np.array_equal(X, before) and not U.any()

        assert call() == (True, False), name
        for key, value in inputs.items():
            variants = [value.astype(np.float32)]
            if not np.asfortranarray(value).flags.c_contiguous:
                variants.append(np.asfortranarray(value))
            for bad in variants:
                assert call(**{key: bad}) == (False, True), (name, key, str(bad.dtype))


@needs_compiled
def test_each_entry_point_refuses_what_is_not_its_own_kind_of_node(solo, talos, planar_walker, floating_walker,
                                                                   monkeypatch):
    """Every segment-wise and per-node call given None or the other kind's node (a planar node to the contact
    node's call, and the reverse), its other arguments as they should be: a ValueError naming the capsule, nothing
    read through it."""
    modes = list(_all_modes(solo, talos, planar_walker, floating_walker))
    nodes = [(name, model, q0, _both(model, kwargs, monkeypatch)[0]) for name, model, kwargs, q0 in modes]
    kinds = {}
    for _, _, _, fast in nodes:
        kinds.setdefault(type(fast._node).__name__, fast._node._node)
    assert set(kinds) == {"ContactNode", "RowsNode"}
    for name, model, q0, fast in nodes:
        node = fast._node
        foreign = kinds["RowsNode" if type(node).__name__ == "ContactNode" else "ContactNode"]
        xs, us = _trajectory(model, q0, fast.nu, 2, 21)
        ndx, nforces = fast.state.ndx, 64
        calls = {
            "step": lambda n: node._step(n, xs[0], us[0], np.empty(fast.nx)),
            "jacobians": lambda n: node._jacobians(n, xs[0], us[0], np.empty((ndx, ndx)), np.empty((ndx, fast.nu))),
            "jacobians_along": lambda n: node._jacobians_along(n, 2, xs, us, np.empty((2, ndx, ndx)),
                                                               np.empty((2, ndx, fast.nu))),
            "forces_along": lambda n: node._forces_along(n, 2, xs, us, np.empty((2, nforces))),
        }
        for what, call in calls.items():
            for bad in (None, foreign):
                with pytest.raises(ValueError, match="PyCapsule"):
                    call(bad)
