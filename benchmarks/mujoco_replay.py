"""``python -m benchmarks.mujoco_replay [--only PATTERN] [--grid N] [--feedback F,...] [--json FILE] [CONFIG ...]``:
the README's MuJoCo table (``--grid`` sets a landing's points per axis of D; the trot's four-dimensional D is
replayed on its config's grid, :data:`GRID_DIMENSIONS`); with CONFIG paths, the same table for those configs
instead of :data:`CONFIGS` (docs/zoo.md's robots beyond the zoo, ``examples/tried/``).

Each listed config is planned as ``rh-ddp plan`` plans it (:func:`rh_ddp.plan.plan`, into a temporary folder) and
its result replayed in MuJoCo as ``rh-ddp simulate`` replays it (:func:`rh_ddp.sim.replay.simulate`) on its own
ground and with the ground raised and lowered by 1 and 2 cm. Nothing here depends on the plan's integrator or
limits: the replay reads dt, the policies and the problem from the result file.

One row per config and method: falls over the grid at the plan's ground, MuJoCo's worst and nominal cost, the worst
with MuJoCo's first post-impact sample (at the detected touchdown, its feet still moving) replaced by the plan's
impact of MuJoCo's pre-impact state ("plan's impact", :mod:`rh_ddp.sim.report`), the plan's own worst and nominal
cost, the sim-to-model gap (the largest state distance between MuJoCo's trajectory and the
plan's closed loop under the same d, over the grid; and the same from one control period after the last impact on),
and falls / worst cost at each terrain offset. A config that cannot be planned or replayed (its MuJoCo model does
not match Pinocchio's, for instance) is a row with the reason, and the run goes on.

``--feedback as-planned,contact-consistent`` replays each plan a second time with the diagnostic execution of
:data:`rh_ddp.sim.replay.FEEDBACK` (its rows' method marked ``*``: the gains' part on the stance contacts'
velocity removed, not the package's policy). Under the table: which feedback each plan stored,
each policy's feedback on its stance contacts' velocity and displacement, and each config's planning and replay
time.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from rh_ddp.errors import RhDdpError
from rh_ddp.outputs import json_safe

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("examples/solo12_landing.toml", "examples/solo12_landing_limits.toml", "examples/zoo/anymal_landing.toml",
           "examples/zoo/talos_legs_landing.toml", "examples/solo12_trot.toml", "examples/two_link_walker.toml")
OFFSETS = (0.01, -0.01, 0.02, -0.02)
#: ``--grid`` sets the points per axis of a D of at most this many dimensions (a landing's 2); a D of more (the
#: trot's 4: 5⁴ = 625 points) is replayed on its config's own grid.
GRID_DIMENSIONS = 2
#: Configs whose Pinocchio model is known not to be their URDF's, the tolerance they are replayed at, and why.
MODEL_TOLERANCE = {"examples/zoo/talos_legs_landing.toml": (
    1e-2, "example-robot-data's talos_legs model counts each sole link's 0.01 kg twice (the loader appends the "
          "legs' inertias, sole included, then adds the sole's body frame with its inertia again): 4e-4 of the "
          "mass, at the ankles, 2.5e-3 of the free-flight accelerations")}


def with_pre_impact_weight(text: str, weight: float) -> str:
    """The config ``text`` with ``[costs] pre_impact_weight = weight`` (rh_ddp.pre_impact_cost), set or replaced."""
    lines = [line for line in text.splitlines() if not line.strip().startswith("pre_impact_weight")]
    if "[costs]" not in (line.strip() for line in lines):
        lines.append("[costs]")
    at = [line.strip() for line in lines].index("[costs]")
    return "\n".join(lines[:at + 1] + [f"pre_impact_weight = {weight!r}"] + lines[at + 1:]) + "\n"


def replay(config: Path, grid: int | None, tolerance: float | None = None,
           feedbacks=("as-planned",), pre_impact_weight: float | None = None) -> list[dict]:
    """One report per feedback of ``feedbacks``, of one plan of ``config``; ``grid`` points per axis of a D of at most
    :data:`GRID_DIMENSIONS` dimensions, a D of more on its config's own grid (``[evaluation] grid``).
    ``pre_impact_weight``: plan the config with that ``[costs] pre_impact_weight`` instead of its own (a copy of
    the config beside the plan; its robot must be named, not a URDF relative to the config)."""
    from rh_ddp.config import load_config
    from rh_ddp.plan import plan
    from rh_ddp.sim.model import ground_height_of
    from rh_ddp.sim.replay import load_plan, simulate, terrain_clearance

    if load_config(config).problem.nd > GRID_DIMENSIONS:
        grid = None
    reports = []
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        result = Path(folder) / "plan.npz"
        if pre_impact_weight is not None:
            copy = Path(folder) / config.name
            copy.write_text(with_pre_impact_weight(config.read_text(), pre_impact_weight))
            config = copy
        plan(config, result)
        t1 = time.perf_counter()
        stored = _stored_feedback(result)
        # a terrain at or above a foot that touches down on it is under that foot at the start: not replayed
        stored_config, problem, _ = load_plan(result)
        clearance = terrain_clearance(problem, ground_height_of(problem, stored_config.text))
        offsets = [h for h in OFFSETS if clearance is None or h < clearance[0]]
        for feedback in feedbacks:
            t2 = time.perf_counter()
            report, _ = simulate(result, grid=grid, terrain_offsets=offsets, model_tolerance=tolerance,
                                 feedback=feedback)
            report["terrain_clearance"] = None if clearance is None else \
                {"height": clearance[0], "frame": clearance[1]}
            for block in report["offsets"]:
                block.pop("runs")  # per-run records: rh-ddp simulate --json has them
            report["plan_time_s"], report["simulate_time_s"] = t1 - t0, time.perf_counter() - t2
            report["stored_feedback"] = stored
            reports.append(report)
    return reports


def _stored_feedback(result: Path) -> dict:
    """{method: the feedback its stored policy has ([solver] feedback, as the plan's report says it)}."""
    from rh_ddp.plan import load_plan_results

    _, metadata = load_plan_results(result)
    methods = metadata.get("report", {}).get("results", {})
    return {method: str(entry.get("feedback", "as-solved")) for method, entry in methods.items()}


def _cost(value) -> str:
    return "inf" if value is None or value == float("inf") else f"{value:.4g}"


def table(rows: list[tuple[str, dict | str]]) -> str:
    head = ["config", "method", "falls", "worst", "nominal", "plan's impact", "plan worst", "plan nominal", "gap",
            "gap after"]
    head += [f"{h * 100:+g} cm falls / worst" for h in OFFSETS]
    lines = []
    for name, report in rows:
        if isinstance(report, str):
            lines.append([name, "—", report] + [""] * (len(head) - 3))
            continue
        blocks = {b["offset"]: b["methods"] for b in report["offsets"]}
        mark = "" if report.get("feedback", "as-planned") == "as-planned" else "*"
        for method in ("hs-ddp", "rh-ddp"):
            s = blocks[0.0][method]
            runs = s["runs"]
            row = [name, method + mark, f"{s['falls']}/{runs}", _cost(s["worst_cost"]), _cost(s["nominal_cost"]),
                   _cost(s["worst_cost_plan_impact"]), _cost(s["plan_worst_cost"]), _cost(s["plan_nominal_cost"]),
                   _cost(s["max_gap"]),
                   _cost(s["max_gap_after_impact"])]
            for h in OFFSETS:
                o = blocks.get(h, {}).get(method)
                row.append("—" if o is None else f"{o['falls']}/{runs} / {_cost(o['worst_cost'])}")
            lines.append(row)
    widths = [max([len(h)] + [len(r[i]) for r in lines if r[1] != "—"]) for i, h in enumerate(head)]
    out = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "-" * (sum(widths) + 2 * (len(widths) - 1))]
    for r in lines:
        out.append(f"{r[0].ljust(widths[0])}  {r[2]}" if r[1] == "—" else "  ".join(c.ljust(w) for c, w in zip(r, widths)))
    return "\n".join(out)


def _gain_notes(name: str, report: dict) -> list[str]:
    """Each stored policy's feedback ([solver] feedback, and on its stance contacts' velocity and displacement:
    rh_ddp.legged.contact_feedback.contact_velocity_gains), one line per method."""
    stored = report.get("stored_feedback", {})
    return [f"{name} {method} (stored: {stored.get(method, '?')}): feedback on the stance contacts' velocity "
            f"|K_v J+| median {g['median_on_contacts']:.3g}, "
            f"max {g['max_on_contacts']:.3g} N·m per m/s; on their displacement |K_q J_p+| median "
            f"{g['median_on_positions']:.3g}, max {g['max_on_positions']:.3g} N·m per m; on the motion they allow "
            f"|K_v N| median {g['median_on_motion']:.3g}, max {g['max_on_motion']:.3g}"
            for method, g in report.get("contact_velocity_gains", {}).items()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.mujoco_replay", description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="the configs whose path contains one of these (comma-separated)")
    parser.add_argument("--grid", type=int, default=None,
                        help="points per axis of a D of at most 2 dimensions (default, and for a D of more: each "
                             "plan's grid)")
    parser.add_argument("--json", type=Path, default=None, help="also write every report there")
    parser.add_argument("--feedback", default="as-planned",
                        help="the executions replayed, comma-separated: as-planned (the package's policy), "
                             "contact-consistent (a diagnostic, rows marked *)")
    parser.add_argument("--pre-impact-weight", type=float, default=None,
                        help="plan every config with this [costs] pre_impact_weight (default: the config's own)")
    parser.add_argument("configs", nargs="*", type=Path, metavar="CONFIG",
                        help="plan and replay these configs instead of the README's")
    args = parser.parse_args(argv)
    feedbacks = [f.strip() for f in args.feedback.split(",") if f.strip()]
    rows, reports, notes = [], {}, []
    # the README's configs from the repository, given ones as the caller names them (relative to where it runs)
    for rel, path in [(str(p), p) for p in args.configs] or [(rel, ROOT / rel) for rel in CONFIGS]:
        if not any(part in rel for part in args.only.split(",")):
            continue
        name = Path(rel).stem
        print(f"{rel} ...", file=sys.stderr, flush=True)
        try:
            tolerance, why = MODEL_TOLERANCE.get(rel, (None, None))
            runs = replay(path, args.grid, tolerance, feedbacks, args.pre_impact_weight)
            report = runs[0]
            if why:
                report["model_note"] = why
                notes.append(f"{name}: replayed with the MuJoCo model within {tolerance:g} of Pinocchio's (mass "
                             f"{report['model']['check']['mass']:.2g}): {why}")
            reports[rel] = report if len(runs) == 1 else runs
            rows += [(name, r) for r in runs]
            times = ", ".join(f"{r['simulate_time_s']:.0f} s ({r['feedback']})" for r in runs)
            notes += _gain_notes(name, report) + [
                f"{name}: planned in {report['plan_time_s']:.0f} s, replayed in {times}"]
            print(table([(name, r) for r in runs]), file=sys.stderr, flush=True)  # each config's rows as they come
        except RhDdpError as exc:
            reports[rel] = {"error": str(exc)}
            rows.append((name, f"not replayed: {exc}"))
    print("MuJoCo replay of the stored policies (rh-ddp simulate): falls over the grid of D, MuJoCo's worst and "
          "nominal cost eq. (2), the plan's own, the sim-to-model gap; then ground raised/lowered")
    print(table(rows))
    for name, report in rows:
        clear = report.get("terrain_clearance") if isinstance(report, dict) else None
        if clear is not None and any(h >= clear["height"] for h in OFFSETS):
            notes.append(f"{name}: —: not replayed at a terrain offset at or above {clear['height']:.4g} m, the height "
                         f"its foot {clear['frame']} starts at above the plan's ground (the terrain would be over it)")
    if any(r.get("feedback", "as-planned") != "as-planned" for _, r in rows if isinstance(r, dict)):
        print("*: the same plan replayed with its gains' part on the stance contacts' velocity removed "
              "(feedback = contact-consistent, a diagnostic: not the package's policy)")
    for note in notes:
        print(note)
    if args.json is not None:
        args.json.write_text(json.dumps(json_safe(reports), indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
