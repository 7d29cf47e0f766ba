"""Contact forces in plan result files and as arrows (issue 15): what ``rh-ddp plan`` stores is what the modes' constraint
dynamics give along the animated rollouts (and holds the weight of a robot at rest), io reads it back checking
every number, ``show --forces`` draws it as arrows that stand on the feet, and a file without forces is refused
in one sentence."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import umsgpack

from browser import chromium_or_skip, screenshot
from test_cli import TINY_PLAN
from test_control_limits import STANDING
from test_meshcat_html import page_commands
from test_result_files import _drop, _members, _set, _stored_config, _with_inf, _with_nan, _write

from rh_ddp.cli import main
from rh_ddp.config import parse_config
from rh_ddp.contact_forces import contact_frames, forces_along, robot_weight
from rh_ddp.io import ResultFileError, load_contact_forces, load_results, save_results
from rh_ddp.plan import load_plan_results, plan, show
from rh_ddp.rollout import animated_disturbances, evaluate

HS = "hs_ddp."


@pytest.fixture(scope="module")
def chromium() -> str:
    return chromium_or_skip()


def _planned(folder: Path, text: str) -> tuple[Path, object]:
    (folder / "config.toml").write_text(text)
    out = Path(plan(folder / "config.toml", folder / "result.npz")["out"])
    return out, parse_config(text, base_dir=folder, source="config.toml").problem


@pytest.fixture(scope="module")
def walker(tmp_path_factory):
    """The planar walker's URDF (planar (x, z) contacts, a stance foot and then the other), n = 10, in a second."""
    return _planned(tmp_path_factory.mktemp("walker"), TINY_PLAN)


@pytest.fixture(scope="module")
def standing(tmp_path_factory):
    """Solo12 standing on three feet, the fourth put down at step 3 ("3d" contacts), n = 10, without torque limits
    (the forces' balance is what is checked)."""
    return _planned(tmp_path_factory.mktemp("standing"),
                    STANDING.replace("[limits]\ntorque = LIMIT\n", "[limits]\ntorque = false\n"))


def _reference_forces(problem, xs, us, frames) -> np.ndarray:
    """Each node's forces straight from its mode's contact_forces, in world axes, (x, 0, z) for a planar one."""
    out = np.zeros((len(us), len(frames), 3))
    for k, node in enumerate(problem.nodes):
        mode = node.dynamics if node.has_control else None
        if not getattr(mode, "contact_frames", ()):
            continue
        f = mode.contact_forces(xs[k], us[k])
        for row, name in zip(f, mode.contact_frames):
            out[k, frames.index(name)] = [row[0], 0.0, row[1]] if mode.contact_type == "planar_xz" else row[:3]
    return out


@pytest.mark.parametrize("fixture", ["walker", "standing"])
def test_the_stored_forces_are_the_modes_contact_forces_along_the_animated_rollouts(fixture, request):
    path, problem = request.getfixturevalue(fixture)
    record = load_contact_forces(path)
    results, metadata = load_plan_results(path)
    assert record.frames == contact_frames(problem) == metadata["contact_forces"]["frames"]
    np.testing.assert_array_equal(record.cases, animated_disturbances(problem))
    assert len(record.cases) == 1 + len(problem.disturbance_set.vertices)  # d = 0 is not a vertex of this box
    assert set(record.forces) == {"hs-ddp", "rh-ddp"}
    for method, forces in record.forces.items():
        assert forces.dtype == np.float64 and forces.shape == (len(record.cases), problem.horizon, len(record.frames), 3)
        ev = evaluate(problem, results[method].policy, record.cases)
        for i in range(len(record.cases)):
            np.testing.assert_allclose(forces[i], _reference_forces(problem, ev.xs[i], ev.us[i], record.frames),
                                       rtol=1e-12, atol=1e-9)
        for m in problem.reset_steps:  # a reset node has no control: no forces
            assert not forces[:, m].any()
        assert np.all(forces[..., 2] >= 0) and forces[..., 2].max() > 0  # the feet push on the ground


def test_a_robot_at_rest_stands_on_its_weight(standing):
    path, problem = standing
    forces = load_contact_forces(path).forces["rh-ddp"][0]  # d = 0
    weight = robot_weight(problem)
    assert weight == pytest.approx(9.81 * 2.5, rel=0.05)  # Solo12 is some 2.5 kg
    # the last nodes: four feet down, the body settled; the normal forces carry the weight, the tangential are small
    np.testing.assert_allclose(forces[-1, :, 2].sum(), weight, rtol=0.03)
    assert np.all(forces[-1, :, 2] > 0.1 * weight) and abs(forces[-1, :, :2].sum(axis=0)).max() < 0.1 * weight
    before = problem.reset_steps[0]
    assert not forces[:before, 3].any() and np.all(forces[:before, :3, 2] > 0)  # HR_FOOT is up before its impact


def test_forces_along_stops_at_a_diverged_rollout(walker):
    path, problem = walker
    results, _ = load_plan_results(path)
    ev = evaluate(problem, results["rh-ddp"].policy, animated_disturbances(problem)[:2])
    xs = ev.xs.copy()
    xs[1, 6:] = np.nan  # the second rollout diverges at node 6
    forces, in_contact = forces_along(problem, xs, ev.us)
    clean, clean_in = forces_along(problem, ev.xs, ev.us)
    assert np.all(np.isfinite(forces)) and not forces[1, 6:].any() and not in_contact[1, 6:].any()
    np.testing.assert_array_equal(forces[1, :6], clean[1, :6])
    np.testing.assert_array_equal(forces[0], clean[0])
    assert in_contact[1, :6].sum() == clean_in[1, :6].sum() > 0


def test_the_forces_round_trip_bit_for_bit(walker, tmp_path):
    path, _ = walker
    results, metadata = load_results(path)
    record = load_contact_forces(path)
    again = save_results(tmp_path / "again.npz", results, metadata, primary="rh-ddp", contact_forces=record)
    back = load_contact_forces(again)
    assert back.frames == record.frames and back.cases.tobytes() == record.cases.tobytes()
    for method in record.forces:
        assert back.forces[method].tobytes() == record.forces[method].tobytes()
    assert load_contact_forces(save_results(tmp_path / "none.npz", results, {})) is None  # none stored, none read


DAMAGE = [
    ("one case too many", _set("contact_forces", lambda a: np.concatenate([a, a[:1]])), "contact_forces",
     "not (cases, n, frames, 3) = (5, 10, 2, 3)"),
    ("a node short", _set(HS + "contact_forces", lambda a: a[:, :-1]), HS + "contact_forces", "n = 10"),
    ("(x, z) only", _set("contact_forces", lambda a: a[..., ::2]), "contact_forces", "has shape (5, 10, 2, 2)"),
    ("rank 3", _set("contact_forces", lambda a: a[0]), "contact_forces", "is a 3-d array"),
    ("NaN", _set(HS + "contact_forces", _with_nan), HS + "contact_forces", "holds NaN or Inf (1 of 300"),
    ("Inf", _set("contact_forces", _with_inf), "contact_forces", "holds NaN or Inf (1 of 300"),
    ("float32", _set("contact_forces", lambda a: a.astype(np.float32)), "contact_forces", "dtype float32"),
    ("object (a pickle)", _set("contact_forces", lambda a: a.astype(object)), "contact_forces", "dtype object"),
    ("missing beside its entry", _drop(HS + "contact_forces"), HS + "contact_forces", "is missing"),
    ("no entry", _stored_config(lambda m: m.pop("contact_forces")), "metadata_json", 'no "contact_forces" entry'),
    ("a frame fewer", _stored_config(lambda m: m["contact_forces"]["frames"].pop()), HS + "contact_forces",
     "(5, 10, 1, 3)"),
    ("repeated frames", _stored_config(lambda m: m["contact_forces"].update(frames=["a", "a"])), "metadata_json",
     "distinct frame names"),
    ("a case of another dimension", _stored_config(lambda m: m["contact_forces"]["cases"][1].append(0.0)),
     "metadata_json", "dimension nd = 2"),
    ("a case not a number", _stored_config(lambda m: m["contact_forces"]["cases"][1].__setitem__(0, "x")),
     "metadata_json", "finite disturbances"),
    ("entry not an object", _stored_config(lambda m: m.update(contact_forces=[1])), "metadata_json", "JSON list"),
]


@pytest.mark.parametrize("damage, member, phrase", [d[1:] for d in DAMAGE], ids=[d[0] for d in DAMAGE])
def test_a_damaged_forces_member_is_named(walker, tmp_path, damage, member, phrase):
    members = _members(walker[0])
    damage(members)
    path = _write(tmp_path / "damaged.npz", members)
    with pytest.raises(ResultFileError) as e:
        load_contact_forces(path)
    text = str(e.value)
    assert "\n" not in text and text.endswith(".") and str(path) in text and f"member {member}" in text, text
    assert phrase in text, text
    load_plan_results(path)  # the results themselves still load: only --forces reads the member
    html = tmp_path / "out.html"
    assert main(["show", str(path), "--html", str(html), "--forces"]) == 2 and not html.exists()


def test_a_file_without_forces_still_loads_and_show_forces_says_so_in_one_sentence(walker, tmp_path, capsys):
    members = _members(walker[0])  # as an rh-ddp from before stored them wrote it
    for name in ("contact_forces", HS + "contact_forces"):
        _drop(name)(members)
    _stored_config(lambda m: m.pop("contact_forces"))(members)
    path = _write(tmp_path / "old.npz", members)
    assert load_contact_forces(path) is None and set(load_plan_results(path)[0]) == {"hs-ddp", "rh-ddp"}
    html = tmp_path / "old.html"
    assert main(["show", str(path), "--html", str(html), "--forces"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert captured.err == (f"rh-ddp: error: {path} holds no contact forces (its robot has no contacts, or it was "
                            f"written before result files held them): show it without --forces.\n")
    assert not html.exists()
    assert main(["show", str(path), "--html", str(html)]) == 0 and html.exists()  # without --forces it shows


def test_plan_forces_needs_html_and_contacts(tmp_path, capsys, monkeypatch):
    import rh_ddp.plan

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_PLAN)
    assert main(["plan", str(cfg), "--out", str(tmp_path / "r.npz"), "--forces"]) == 2
    assert "--forces draws the contact forces in the animation: give --html FILE too" in capsys.readouterr().err
    # every robot a config builds stands on something; one without contacts is refused before solving
    monkeypatch.setattr(rh_ddp.plan, "contact_frames", lambda problem: [])
    monkeypatch.setattr(rh_ddp.plan, "solve_config", lambda *a: pytest.fail("solved although --forces cannot draw"))
    assert main(["plan", str(cfg), "--out", str(tmp_path / "w.npz"), "--html", str(tmp_path / "w.html"),
                 "--forces"]) == 2
    assert "plans a robot without contacts: there are no contact forces to draw" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


def _arrow_commands(page: str) -> tuple[set, dict]:
    """(paths of the arrows' objects, {arrow path: its animation tracks}) in a written page."""
    objects, tracks = set(), {}
    for data in page_commands(page)[1]:
        command = umsgpack.unpackb(data)
        if command["type"] == "set_object" and "/forces/" in command["path"]:
            objects.add(command["path"])
        if command["type"] == "set_animation":
            for clip in command["animations"]:
                if "/forces/" in clip["path"]:
                    tracks[clip["path"]] = {t["name"]: t["keys"] for t in clip["clip"]["tracks"]}
    return objects, tracks


def test_show_forces_draws_an_arrow_per_robot_and_frame_scaled_to_the_force(standing, tmp_path):
    path, problem = standing
    html = tmp_path / "forces.html"
    show(path, html=html, forces=True)
    page = html.read_text(encoding="utf-8")
    assert "arrows: contact forces" not in page  # (the notes are pictures, not text: checked on screen below)
    objects, tracks = _arrow_commands(page)
    robots = 2 * len(animated_disturbances(problem))
    assert len(tracks) == robots * 4 and len(objects) == 2 * len(tracks)  # a shaft and a head per arrow
    record = load_contact_forces(path)
    f = record.forces["rh-ddp"][0]  # the nominal RH-DDP robot, (n, frames, 3)
    n = problem.horizon
    nominal_rh = sorted(p for p in tracks if "/1_rh-ddp/0_d_=_0" in p)
    assert len(nominal_rh) == 4
    scales = []
    for j, p in enumerate(nominal_rh):
        keys = {name: track for name, track in tracks[p].items()}
        assert [k["time"] for k in keys[".scale"]] == [k["time"] for k in keys[".quaternion"]]
        for scale, turn in zip(keys[".scale"], keys[".quaternion"]):
            force = f[min(int(scale["time"]), n - 1), j]  # state n and the held end: the last node's force
            if not force.any():  # no contact: scaled to nothing
                assert max(scale["value"]) < 1e-6
                continue
            assert scale["value"][0] == scale["value"][2] == 1.0
            scales.append(scale["value"][1] / np.linalg.norm(force))
            x, y, z, w = turn["value"]  # the arrow's axis, its local +y turned by the quaternion, is along the force
            axis = [2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)]
            np.testing.assert_allclose(axis, force / np.linalg.norm(force), atol=1e-9)
    assert len(scales) > 20
    np.testing.assert_allclose(scales, scales[0], rtol=1e-9)  # one scale: each length proportional to its force
    assert not f[:problem.reset_steps[0], 3].any()  # (the raised foot's arrow was among the hidden ones)


@pytest.mark.slow
def test_the_arrows_stand_up_from_the_feet_on_screen(chromium, standing, tmp_path):
    """Slow (marked slow, run in CI): headless Chromium renders two exported pages and compares screenshots; on a
    loaded machine the browser alone takes most of a minute, and it cannot be made smaller than one page of
    each kind."""
    path, _ = standing
    with_forces, without = tmp_path / "with.html", tmp_path / "without.html"
    from rh_ddp.viz.layout import page_layout

    with page_layout("grid"):  # each case's robot apart: its four arrows their own blobs
        show(path, html=with_forces, forces=True)
        show(path, html=without)
    from rh_ddp.viz.meshcat import ARROW_COLOR

    def arrow_pixels(picture):
        # the arrows' magenta, lit: red and blue well above green
        r, g, b = picture[..., 0], picture[..., 1], picture[..., 2]
        return (r - g > 80) & (b - g > 60)

    shot = screenshot(chromium, with_forces, "#t=0.08", budget_ms=3000, window=(1400, 800))
    assert not arrow_pixels(screenshot(chromium, without, "#t=0.08", budget_ms=3000, window=(1400, 800))).any()
    assert ARROW_COLOR[1] == 0.0 and ARROW_COLOR[0] > ARROW_COLOR[2] > 0.5
    mask = arrow_pixels(shot)
    assert mask.sum() > 500, mask.sum()  # 24 arrows of some tens of pixels each
    # the arrows of the top lane stand above its ground and point up: each blob is taller than wide
    from scipy import ndimage

    labels, count = ndimage.label(mask)
    assert count >= 12
    boxes = ndimage.find_objects(labels)
    tall = [box for box in boxes if (box[0].stop - box[0].start) >= (box[1].stop - box[1].start)]
    assert len(tall) >= 0.75 * count, [(b[0].stop - b[0].start, b[1].stop - b[1].start) for b in boxes]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))


class _Mode:
    """A stance mode of two contacts whose forces are a function of (x, u) that turns NaN where x[0] > 4 (a model
    that fails from a finite state); with ``along`` it also has contact_forces_along (world axes, every row)."""

    def __init__(self, contact_type, frames, along):
        self.contact_type, self.contact_frames = contact_type, frames
        self.width = {"3d": 3, "6d": 6, "planar_xz": 2}[contact_type]
        if along:
            self.contact_forces_along = lambda X, U: np.stack([self.contact_forces(x, u).ravel()
                                                               if np.isfinite(x).all() and np.isfinite(u).all()
                                                               else np.full(2 * self.width, np.nan)
                                                               for x, u in zip(X, U)])

    def contact_forces(self, x, u):
        assert np.isfinite(x).all() and np.isfinite(u).all()  # as ContactDynamics, which refuses them
        f = np.outer([1.0, -2.0], np.arange(1, self.width + 1)) * (x[0] + u[0]) + x[1]
        return f * np.nan if x[0] > 4 else f


def _per_node_forces(problem, xs, us, frames):
    """The oracle: rollout by rollout, node by node, stopping at the first node whose inputs or forces are not
    finite (the module docstring's rule)."""
    g, n = us.shape[:2]
    F, mask = np.zeros((g, n, len(frames), 3)), np.zeros((g, n, len(frames)), dtype=bool)
    for i in range(g):
        stopped = False
        for seg in problem.segments:
            if stopped or not seg.node.has_control:
                continue
            mode = seg.node.dynamics
            for k in range(seg.lo, seg.hi):
                if not (np.isfinite(xs[i, :k + 1]).all() and np.isfinite(us[i, :k + 1]).all()):
                    stopped = True
                    break
                f = mode.contact_forces(xs[i, k], us[i, k])
                if not np.isfinite(f).all():
                    stopped = True
                    break
                for row, name in zip(f, mode.contact_frames):
                    j = frames.index(name)
                    F[i, k, j] = [row[0], 0.0, row[1]] if mode.contact_type == "planar_xz" else row[:3]
                    mask[i, k, j] = True
    return F, mask


@pytest.mark.parametrize("contact_type", ["3d", "6d", "planar_xz"])
@pytest.mark.parametrize("along", [True, False])
def test_forces_along_is_the_per_node_rule_on_every_path(contact_type, along):
    """forces_along, one call a segment (or node by node where a mode has no world-axes contact_forces_along: "6d",
    or none at all), against the per-node oracle: two stance segments around a reset, a rollout whose state turns
    NaN, one whose forces turn NaN from a finite state (and so has none after it, in the next segment either)."""
    from types import SimpleNamespace

    first, second = _Mode(contact_type, ["a", "b"], along), _Mode(contact_type, ["b", "c"], along)
    stance = lambda mode, lo, hi: SimpleNamespace(node=SimpleNamespace(dynamics=mode, has_control=True), lo=lo, hi=hi)
    problem = SimpleNamespace(segments=[stance(first, 0, 4), SimpleNamespace(
        node=SimpleNamespace(dynamics=None, has_control=False), lo=4, hi=5), stance(second, 5, 8)])
    rng = np.random.default_rng(5)
    xs, us = rng.uniform(-1, 1, (4, 9, 3)), rng.uniform(-1, 1, (4, 8, 2))
    xs[1, 6:] = np.nan             # diverges in the second segment
    xs[2, 2, 0] = 5.0              # the model's forces are NaN at node 2: none from there on
    us[3, 1] = np.inf              # a control that is not finite at node 1
    frames = contact_frames(problem)
    assert frames == ["a", "b", "c"]
    F, mask = forces_along(problem, xs, us)
    F_ref, mask_ref = _per_node_forces(problem, xs, us, frames)
    np.testing.assert_array_equal(mask, mask_ref)
    np.testing.assert_allclose(F, F_ref, rtol=0, atol=1e-15)
    assert mask[0].sum() == 2 * 7 and not mask[2, 2:].any() and mask[2, :2].all(axis=0)[:2].all()
    assert not mask[3, 1:].any() and not mask[1, 6:].any() and mask[1, 5].sum() == 2
