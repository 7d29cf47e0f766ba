"""The figure every plan saves beside its result (rh_ddp.viz.plan_figure): where it goes, the one overwrite rule
for every file rh-ddp writes, what it draws, and the cost map's projection for nd > 2."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from rh_ddp import cli
from rh_ddp.viz import cases
from rh_ddp.viz import plan_figure as pf
from test_cli import TINY_PLAN


@pytest.fixture
def tiny_plan(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_PLAN)
    return path


def test_the_figure_is_saved_beside_the_result_under_the_overwrite_rule(tmp_path, tiny_plan, capsys):
    from PIL import Image

    out = tmp_path / "r.npz"
    assert cli.main(["plan", str(tiny_plan), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    figure = tmp_path / "r_gaits.png"
    assert report["figure"] == str(figure) and report["figures_skipped"] == {}
    assert pf.plan_figure_path(out) == figure
    picture = np.asarray(Image.open(figure).convert("RGB")).astype(int)
    for colour in cases.CASE_COLORS[:4]:  # every vertex's colour is in it (lines, legend)
        assert (np.abs(picture - 255 * np.asarray(colour)).max(axis=2) < 40).sum() > 20, colour
    # without --force an existing figure is kept, and nothing is written: not the result file either
    out.unlink()
    figure.write_bytes(b"keep me")
    assert cli.main(["plan", str(tiny_plan), "--out", str(out)]) == 2
    assert "the figure" in capsys.readouterr().err and figure.read_bytes() == b"keep me" and not out.exists()
    assert sorted(os.listdir(tmp_path)) == ["r_gaits.png", "tiny.toml"]
    assert cli.main(["plan", str(tiny_plan), "--out", str(out), "--force", "--quiet"]) == 0
    assert figure.read_bytes()[:4] == b"\x89PNG" and out.exists()


def test_the_cost_map_of_nd_3_is_the_worst_over_the_third_component():
    d = np.array(np.meshgrid([-1, 1], [-1, 0, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    costs = d[:, 0] + 10 * d[:, 1] + 100 * d[:, 2]
    d1, d2, cells = pf.cost_cells(d.astype(float), costs.astype(float))
    assert list(d1) == [-1, 1] and list(d2) == [-1, 0, 1]
    assert cells == pytest.approx(np.array([[a + 10 * b + 100 for b in (-1, 0, 1)] for a in (-1, 1)]))
    # a grid point that is missing (a polytope D cut the box's grid) leaves its cell blank
    _, _, cut = pf.cost_cells(d[1:].astype(float), costs[1:].astype(float))
    assert np.isfinite(cut).sum() == 6 and np.isfinite(cells).all()


def test_the_still_is_taken_where_the_cases_part_most_after_the_touchdown():
    base = np.zeros((3, 10, 3))
    base[1, 6, 0], base[2, 3, 2] = 0.05, -0.01   # before the reset at step 4 a difference is not the disturbance's
    base[2, :4, 0] = 1.0
    assert pf.widest_spread_step(base, 4) == 6
    assert pf.widest_spread_step(base, 9) == 9  # nothing after the last step: the end


def test_a_stick_figure_joins_each_joint_to_its_parent():
    import pinocchio as pin

    model = pin.buildSampleModelHumanoidRandom()
    q = pin.neutral(model)
    segments = pf.stick_segments(model, q, [model.frames[-1].name])
    joints = sum(1 for j in range(2, model.njoints) if model.parents[j] > 0)
    assert segments.shape == (joints + 1, 2, 3) and np.all(np.isfinite(segments))
