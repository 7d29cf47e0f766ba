"""``--layout overlay|grid`` on ``rh-ddp plan/show/simulate --html``: one default (rh_ddp.viz.layout.DEFAULT_LAYOUT,
the overlay) for every page, the grid on request, and the flag refused in one sentence where no page is drawn.

The page's layout is read from the scene it holds: in the overlay every case of a lane stands at one place (its
node's translation), in the grid each case has its own column.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from rh_ddp import cli, plan
from rh_ddp.viz import layout as vl
from test_anim_ground import page_commands, translation_of
from test_cli import TINY_PLAN


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    folder = tmp_path_factory.mktemp("layout")
    (folder / "tiny.toml").write_text(TINY_PLAN)
    plan.plan(folder / "tiny.toml", folder / "tiny.npz")
    return folder / "tiny.npz"


def case_columns(html) -> set[float]:
    """The x of every case's node in the first lane of the page."""
    commands = page_commands(html.read_text(encoding="utf-8"))
    nodes = translation_of(commands, r"/meshcat/rh_ddp/rows/0_[^/]+/[0-9]+_[^/]+")
    assert len(nodes) >= 3  # d = 0 and the vertices
    return {round(float(t[0]), 9) for t in nodes}


@pytest.mark.parametrize("flag, layout", [([], vl.DEFAULT_LAYOUT), (["--layout", "grid"], "grid"),
                                          (["--layout", "overlay"], "overlay")])
def test_show_draws_the_layout_asked_for(result, flag, layout, capsys):
    html = result.parent / f"show_{layout}_{len(flag)}.html"
    assert cli.main(["show", str(result), "--html", str(html), *flag]) == 0
    columns = case_columns(html)
    assert (len(columns) == 1) == (layout == "overlay"), columns


def test_the_default_is_the_overlay_everywhere():
    assert vl.DEFAULT_LAYOUT == "overlay" and vl.current_layout() == "overlay"
    with vl.page_layout("grid"):
        assert vl.current_layout() == "grid"
        with vl.page_layout(None):
            assert vl.current_layout() == vl.DEFAULT_LAYOUT
    assert vl.current_layout() == vl.DEFAULT_LAYOUT
    for command in ("plan", "show", "simulate"):
        text = cli.build_parser()._subparsers._group_actions[0].choices[command].format_help()
        assert re.search(r"--layout \{overlay,grid\}", text) and "default overlay" in " ".join(text.split())


@pytest.mark.parametrize("argv", [["plan", "CONFIG", "--out", "r.npz", "--layout", "grid"],
                                  ["simulate", "RESULT", "--layout", "overlay"]])
def test_a_layout_without_a_page_is_one_sentence(tmp_path, argv, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "CONFIG").write_text(TINY_PLAN)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--layout is the animation's: give --html FILE too" in err, err
    assert not any(tmp_path.glob("*.npz"))


def test_an_unknown_layout_is_refused_by_the_command_line(capsys):
    assert cli.main(["show", "r.npz", "--layout", "tiles"]) == 2
    assert "invalid choice: 'tiles'" in capsys.readouterr().err
