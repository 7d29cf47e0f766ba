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


def test_the_tradeoff_figure_draws_each_configs_points_in_its_own_panel(tmp_path, monkeypatch):
    """One panel a config, each method's curve through its (nominal, worst) points in the sweep's order, each point
    labelled with its value (viz.tradeoff_plot: the panel loop and the plotted data had no test of what is drawn)."""
    from rh_ddp.viz import tradeoff_plot

    drawn = []
    monkeypatch.setattr(tradeoff_plot, "save_figure", lambda fig, path, outputs=None: drawn.append(fig) or path)
    points = {"a.toml": {"hs-ddp": [("0.1", 1.0, 2.0), ("0.2", 1.5, 3.0)], "rh-ddp": [("0.1", 1.2, 1.8)]},
              "b.toml": {"rh-ddp": [("x", 4.0, 5.0), ("y", 4.5, 5.5), ("z", 5.0, 6.5)]}}
    tradeoff_plot.plot_tradeoff(points, tmp_path / "t.png", key="disturbance.upper")
    (fig,) = drawn
    axes = fig.axes
    assert len(axes) == len(points) and all(ax.lines for ax in axes)  # one row of panels, none left empty
    assert [ax.get_title() for ax in axes] == ["a.toml: disturbance.upper swept", "b.toml: disturbance.upper swept"]
    for ax, methods in zip(axes, points.values()):
        assert len(ax.lines) == len(methods)
        for line, curve in zip(ax.lines, methods.values()):
            assert list(line.get_xdata()) == [p[1] for p in curve] and list(line.get_ydata()) == [p[2] for p in curve]
        labels = [(t.get_text(), tuple(t.xy)) for t in ax.texts]
        assert labels == [(p[0], (p[1], p[2])) for curve in methods.values() for p in curve]


def test_the_double_integrators_options_after_x0_are_keyword_only():
    """double_integrator_problem(x0, *, robust=..., ...): x0 by position or by name, every other option by name only
    (a positional False would silently be read as robust=False)."""
    from rh_ddp import double_integrator_problem

    by_name = double_integrator_problem(x0=(0.1, 0.2), robust=False)
    assert by_name.x0.tolist() == [0.1, 0.2] and by_name.disturbance_set.vertices.tolist() == [[0.0]]
    with pytest.raises(TypeError):
        double_integrator_problem((0.1, 0.2), False)


def test_an_ignored_robust_model_is_set_back_to_the_epigraph_and_the_other_options_kept():
    """read_options: robust_model "lse" on a problem with two uncertain resets is said and read as the default, the
    epigraph; an option the solver reads (max_iter) is kept as given."""
    import warnings

    from rh_ddp import SolverOptions, double_integrator_problem
    from rh_ddp.config.solver_options import read_options
    from rh_ddp.solvers.options import IgnoredOptionWarning

    two = double_integrator_problem(reset_steps=(400, 800))
    with pytest.warns(IgnoredOptionWarning, match="robust_model"):
        read = read_options(SolverOptions(robust_model="lse", max_iter=7), two, "x.toml")
    assert read.robust_model == "epigraph" and read.max_iter == 7
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        one = read_options(SolverOptions(robust_model="lse", max_iter=7), double_integrator_problem(), "x.toml")
    assert one.robust_model == "lse" and one.max_iter == 7


def test_a_builtin_config_is_frozen():
    """What a robot module makes of a builtin config is a value: the document and its key sets cannot be rebound
    after the module returned them (config.builtin.BuiltinConfig)."""
    import dataclasses

    from rh_ddp.config.builtin import BuiltinConfig

    made = BuiltinConfig(document={"robot": {}}, label="x")
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.label = "y"


def _coinciding(curves, fraction=None):
    from rh_ddp.viz.coinciding import VISIBLE_FRACTION, coinciding_labels

    labels = {m: m.upper() for m in curves}
    return coinciding_labels(curves, labels, VISIBLE_FRACTION if fraction is None else fraction)


def test_curves_coincide_within_the_fraction_of_each_axis_own_plotted_range():
    """viz.coinciding: the tolerance is the fraction of each axis's span over every curve, whatever its size (a span
    of 0.5 is not rounded up to 1); a difference of exactly the tolerance still coincides, one above it does not."""
    x = np.array([0.0, 0.5])
    apart = _coinciding({"a": (x, x), "b": (x + np.array([0.0, 0.003]), x)})  # 0.003 > 0.004 * 0.503
    assert apart == {"a": "A", "b": "B"}
    near = _coinciding({"a": (x, x), "b": (x + np.array([0.0, 0.0015]), x)})  # 0.0015 < 0.004 * 0.5015
    assert near["b"] == "B (coincides with A)"
    y = np.array([0.0, 4.0])
    edge = _coinciding({"a": (y,), "b": (y + np.array([2.0, 0.0]),)}, fraction=0.5)  # span 4, tolerance 2
    assert edge["b"] == "B (coincides with A)"
    over = _coinciding({"a": (y,), "b": (y + np.array([2.5, 0.0]),)}, fraction=0.5)  # span 4, tolerance 2
    assert over["b"] == "B"


def test_equal_constant_curves_and_empty_curves_coincide_and_different_lengths_never():
    one = np.array([1.0, 1.0])
    assert _coinciding({"a": (one, 2 * one), "b": (one, 2 * one)})["b"] == "B (coincides with A)"  # no span at all
    empty = np.array([])
    assert _coinciding({"a": (empty,), "b": (empty,)})["b"] == "B (coincides with A)"
    assert _coinciding({"a": (one,), "b": (np.ones(3),)})["b"] == "B"


def test_a_plastic_impact_refuses_components_outside_the_state_and_takes_both_ends():
    from rh_ddp.events.reset import PlasticImpact

    for stopped in ([3], [-1], [0, 3], [-1, 1]):
        with pytest.raises(ValueError, match="outside a state of size 3"):
            PlasticImpact(stopped, 3)
    for stopped in ([0], [2], [0, 2], []):
        impact = PlasticImpact(stopped, 3)
        out = impact.apply(np.array([1.0, 2.0, 3.0]))
        assert [i for i in range(3) if out[i] == 0.0] == stopped


@pytest.mark.parametrize("periods", [-1, 0, 1, 3])
def test_carried_on_moves_the_configuration_by_periods_dt_v_and_keeps_the_velocity(periods):
    """state.carried_on: x ⊕ (periods·dt·v, 0) for any whole number of periods (x itself at 0), over leading
    dimensions."""
    from rh_ddp.state import EuclideanState, carried_on

    x = np.array([[1.0, -2.0, 0.5, 4.0], [0.0, 0.0, -1.0, 2.0]])  # (q, v) with nq = nv = 2
    got = carried_on(EuclideanState(4), x, periods, 0.01)
    np.testing.assert_allclose(got, np.c_[x[:, :2] + periods * 0.01 * x[:, 2:], x[:, 2:]], rtol=0, atol=1e-15)
    assert got is not x


class _Plan:
    """A stand-in for an event-tree result: refine_grounds reads its costs, worst case, policy and bookkeeping."""

    def __init__(self, worst, costs=(1.0,), iterations=1):
        from types import SimpleNamespace

        self.worst_cost, self.costs, self.iterations = worst, np.asarray(costs, dtype=float), iterations
        self.solve_time_s, self.history, self.message = 1.0, [worst], "solved"
        self.policy = SimpleNamespace(pre="pre", post_law=lambda g: ("post", round(g, 9)))


def _refine(monkeypatch, cost_of, worst, planned=(-0.01, 0.01), evaluated=(-0.01, 0.0, 0.01), costs=(1.0,)):
    """refine_grounds with the rollout's cost at each ground given by ``cost_of(h)`` and each new solve returning a
    plan whose worst case is the cost there: the grounds it solved for, in order."""
    from types import SimpleNamespace

    from rh_ddp.events import refine

    def updated(plan, **changes):  # dataclasses.replace for the stand-in
        plan.__dict__.update(changes)
        return plan

    monkeypatch.setattr(refine, "event_rollout", lambda problem, policy, g: SimpleNamespace(cost=cost_of(round(g, 9))))
    monkeypatch.setattr(refine, "BranchedEventPolicy", lambda grounds, pre, posts: (tuple(grounds), pre, posts))
    monkeypatch.setattr(refine, "replace", updated)
    solved = []

    def solve(grounds, init):
        solved.append(tuple(np.round(grounds, 9)))
        return _Plan(worst=max(cost_of(round(g, 9)) for g in grounds))

    plan, grounds = refine.refine_grounds(None, 0.0, _Plan(worst, costs), np.array(planned), np.array(evaluated), solve)
    return plan, grounds, solved


def test_the_ground_refinement_adds_the_costliest_ground_only_beyond_the_tolerance(monkeypatch):
    """events.refine: a ground between the planned ones joins them when the plan costs more there than its planned
    worst case times 1 + tol; exactly at that bound, or within it, nothing is solved again; a plan with a planned
    ground it never reached (a cost not finite) is not refined."""
    from rh_ddp.events.refine import GROUND_REFINE_TOL

    worst = 2.0
    edge = worst * (1.0 + GROUND_REFINE_TOL)
    _, grounds, solved = _refine(monkeypatch, lambda h: edge if h == 0.0 else 1.0, worst)
    assert solved == [] and grounds.tolist() == [-0.01, 0.01]
    _, _, solved = _refine(monkeypatch, lambda h: worst * (1.0 + 0.5 * GROUND_REFINE_TOL) if h == 0.0 else 1.0, worst)
    assert solved == []  # within the tolerance above the worst case
    plan, grounds, solved = _refine(monkeypatch, lambda h: 2.5 if h == 0.005 else 1.0, worst,
                                    evaluated=(-0.01, 0.005, 0.01))
    assert solved == [(-0.01, 0.005, 0.01)] and grounds.tolist() == [-0.01, 0.005, 0.01]
    assert "(refined: the ground +0.50 cm added, where the plan cost 2.5 against its planned worst 2)" in plan.message
    assert plan.iterations == 2 and plan.solve_time_s == 2.0 and plan.history == [2.0, 2.5]
    _, _, solved = _refine(monkeypatch, lambda h: 2.5 if h == 0.0 else 1.0, worst, costs=(1.0, np.inf))
    assert solved == []
    # a ground within 1e-12 of a planned one is that ground (np.isclose takes equal values at any tolerance)
    _, grounds, solved = _refine(monkeypatch, lambda h: 2.5 if h == 0.01 else 1.0, worst,
                                 evaluated=(-0.01, 0.0, 0.01 + 1e-13))
    assert solved == []


def test_the_case_colours_are_matplotlibs_tab10_without_its_grey_and_the_nominal_a_darker_grey():
    """viz.cases' palette as its comment says: tab10 in order without its grey (index 7), every component in [0, 1]
    (hex_color of one outside would wrap into another colour), and the nominal case a grey darker than tab10's."""
    from matplotlib import colormaps

    from rh_ddp.viz.cases import CASE_COLORS, NOMINAL_COLOR, hex_color

    tab10 = [tuple(colormaps["tab10"](i)[:3]) for i in range(10)]
    np.testing.assert_allclose(CASE_COLORS, [c for i, c in enumerate(tab10) if i != 7], atol=1e-3)
    assert all(0.0 <= c <= 1.0 for rgb in CASE_COLORS + (NOMINAL_COLOR,) for c in rgb)
    assert len(set(NOMINAL_COLOR)) == 1 and NOMINAL_COLOR[0] < tab10[7][0]
    assert len({hex_color(c) for c in CASE_COLORS + (NOMINAL_COLOR,)}) == len(CASE_COLORS) + 1


def test_a_colour_is_sent_to_meshcat_as_matplotlibs_hex_of_it():
    """viz.cases.hex_color is the 0xRRGGBB integer of matplotlib's to_hex (each channel round(255 c)): the primaries,
    white, black, and every colour of the palette."""
    from matplotlib.colors import to_hex

    from rh_ddp.viz.cases import CASE_COLORS, NOMINAL_COLOR, hex_color

    assert [hex_color(c) for c in ((1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1), (0, 0, 0))] == \
        [0xFF0000, 0x00FF00, 0x0000FF, 0xFFFFFF, 0x000000]
    for rgb in CASE_COLORS + (NOMINAL_COLOR, (0.2, 0.6, 0.9, 0.5)):  # (an alpha channel is left out)
        assert hex_color(rgb) == int(to_hex(rgb[:3])[1:], 16)


def test_the_cases_take_the_palettes_colours_in_order_and_around_again_past_its_end():
    """viz.cases.label_colors: the nominal case its grey, a colour given for a label that colour, every other label
    the palette's next colour, in order, starting again from the first past the palette's end (20 cases)."""
    from rh_ddp.viz.cases import CASE_COLORS, NOMINAL_COLOR, NOMINAL_LABEL, label_colors

    labels = [f"d = ({i:+.2f})" for i in range(1, 21)]
    colors = label_colors([NOMINAL_LABEL] + labels, None)
    assert colors[NOMINAL_LABEL] == NOMINAL_COLOR
    assert [colors[label] for label in labels] == [CASE_COLORS[i % len(CASE_COLORS)] for i in range(20)]
    given = label_colors(labels[:3], {labels[1]: (0.1, 0.2, 0.3, 1.0)})
    assert given == {labels[0]: CASE_COLORS[0], labels[1]: (0.1, 0.2, 0.3), labels[2]: CASE_COLORS[1]}


def test_a_foot_heights_state_index_must_lie_in_the_state():
    """events.guard.StateComponentHeight takes indices 0 .. nx − 1, the first and the last included, and refuses
    −1 (which numpy would read as the last component) and nx by name."""
    from rh_ddp.events.guard import GroundGuard, StateComponentHeight

    x = np.array([0.3, -1.0, 2.0])
    for index in (0, 2):
        foot = StateComponentHeight(index, 3)
        assert foot.value(x) == x[index] and foot.gradient(x).tolist() == np.eye(3)[index].tolist()
        assert GroundGuard(foot, 0.5).value(x) == x[index] - 0.5
    for index in (-1, 3):
        with pytest.raises(ValueError, match=f"state index {index} is outside the state of size 3"):
            StateComponentHeight(index, 3)


def test_the_base_tilt_is_the_angle_between_the_bases_z_axis_and_the_worlds():
    """legged.falls.base_tilt from the quaternion in x[3:7] (x, y, z, w), against Pinocchio's rotation matrix
    (arccos of its (2, 2) entry), for random orientations and positions on a stack of states; a pure yaw tilts
    nothing and a roll of a tilts by a; NaN stays NaN."""
    import pinocchio as pin

    from rh_ddp.legged.falls import base_tilt

    rng = np.random.default_rng(5)
    xs = np.zeros((2, 3, 7 + 6))
    xs[..., :3] = rng.uniform(-1.0, 1.0, (2, 3, 3))
    quats = rng.standard_normal((2, 3, 4))
    xs[..., 3:7] = quats / np.linalg.norm(quats, axis=-1, keepdims=True)
    expected = np.array([[np.arccos(np.clip(pin.Quaternion(*q[[3, 0, 1, 2]]).matrix()[2, 2], -1, 1))
                          for q in row] for row in xs[..., 3:7]])
    np.testing.assert_allclose(base_tilt(xs), expected, atol=1e-12)
    yaw, roll = np.zeros(13), np.zeros(13)
    yaw[2], yaw[3:7] = 0.4, [0.0, 0.0, np.sin(0.6), np.cos(0.6)]
    roll[2], roll[3:7] = 0.4, [np.sin(0.15), 0.0, 0.0, np.cos(0.15)]
    assert abs(base_tilt(yaw)) < 1e-12 and np.isclose(base_tilt(roll), 0.3)
    nan = roll.copy()
    nan[4] = np.nan
    assert np.isnan(base_tilt(nan))
    # upside down about a diagonal: x² + y² rounds to 1 + 2e-16, cos(tilt) to -1 - 4e-16, which the clip holds at π
    flipped = np.zeros(13)
    flipped[3:7] = [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]
    assert base_tilt(flipped) == np.pi
