"""``python -m benchmarks.zoo [--only PATTERN] [--json FILE] [--grid N] [--robust-model MODEL] [--nominal-weight W]``: every config in ``examples/zoo/``
planned as ``rh-ddp plan`` plans it, in one table.

Each config goes through :func:`rh_ddp.plan.plan`, the function the command line calls (HS-DDP, RH-DDP warm-started
from it, the closed-loop grid over D, the lower bound), its result file written to a temporary folder and deleted.
The table has one row per config: the robot, the task (the file's name after the robot's), and per method its
status with the solver's message in a few words, iterations, falls on the grid and worst and nominal costs; then
RH-DDP's worst case and nominal cost against HS-DDP's (the trade-off), each method's worst case over the lower
bound, and the wall time of the whole plan. A config that is refused or raises is a row with its error, and the
run goes on. ``--grid N`` evaluates every config on an N x N grid instead of its own (the zoo's configs say 11,
as the Solo12 example; the whole zoo takes about a minute and a half on two cores); ``--only PATTERN`` keeps the
configs whose file name contains it; ``--json FILE`` writes every report (or error) as well. A second table gives
each method's worst use of every limit in force over the points its verification tried; ``--robust-model lse`` plans RH-DDP with the paper's
log-sum-exp instead of the configs' default (README, "Why RH-DDP's line search stops").
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from pathlib import Path

from rh_ddp.errors import RhDdpError
from rh_ddp.plan import plan
from rh_ddp.solver import POLICIES, ROBUST_MODELS

ZOO = Path(__file__).resolve().parents[1] / "examples" / "zoo"
METHODS = (("hs-ddp", "HS"), ("rh-ddp", "RH"))
#: The grid the zoo's configs evaluate on (``[evaluation] grid``): 11 x 11 as the Solo12 example; every config takes
#: seconds, so the whole zoo runs in a few minutes on two cores.
DEFAULT_GRID = 11

#: The solver's messages, shortened to what they say (the first match wins); the full message is in the JSON.
SHORT = (("cannot follow the tree policy", "one trajectory cannot follow"), ("within", "at the bound"), ("gave NaN or Inf", "NaN trial step"),
         ("line search found no decrease", "no decrease"), ("reduction below tolerance", ""),
         ("iteration cap", "iteration cap"), ("constraint violation", "constraints not held"),
         ("stayed indefinite", "Q_uu indefinite"))


def short_message(record: dict) -> str:
    """The status and the reason in a few words, e.g. "failed: no decrease" or "converged: at the bound" (a
    converged solve's "expected reduction below tolerance" says nothing more than its status)."""
    message = record.get("message", "")
    words = [w for key, w in SHORT if key in message]
    reasons = [words[0] if words else message.split(";")[0][:24]]
    if "cannot absorb" in message:  # the lower bound's judgement (rh_ddp.plan.judge_against_bound)
        reasons.append(">1.5x bound")
    reasons = [r for r in reasons if r]
    return record["status"] + (": " + ", ".join(reasons) if reasons else "")


def with_key(text: str, section: str, key: str, value: str) -> str:
    """The config's text with ``[section] key = value`` (value as TOML: its line replaced, else added to the
    section, else the section appended)."""
    lines = text.splitlines()
    try:
        start = lines.index(f"[{section}]")
    except ValueError:
        return text + f"\n[{section}]\n{key} = {value}\n"
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    at = next((i for i in range(start + 1, end) if re.match(rf"{key}\s*=", lines[i])), None)
    if at is None:
        lines.insert(start + 1, f"{key} = {value}")
    else:
        lines[at] = f"{key} = {value}"
    return "\n".join(lines) + "\n"


def with_grid(text: str, grid: int) -> str:
    """The config's text with ``[evaluation] grid = grid``."""
    return with_key(text, "evaluation", "grid", str(grid))


def robot_and_task(path: Path) -> tuple[str, str]:
    """(robot, task) from a zoo config's file name ``<robot>_<task>.toml``: the task is the last word (a robot's
    name may hold underscores, "talos_legs"); a config from elsewhere is named by its file ("—" for the task)."""
    if path.resolve().parent != ZOO.resolve():
        return path.stem, "—"
    robot, _, task = path.stem.rpartition("_")
    return robot, task


def plan_one(path: Path, grid: int | None, folder: Path, robust_model: str | None = None,
             nominal_weight: float | None = None, policy: str | None = None) -> dict:
    """{"config", "robot", "task", "report" or "error", "time_s"}: one config planned through rh_ddp.plan.plan.
    With ``grid`` (``robust_model``, ``nominal_weight``, ``policy``) the config is planned from a copy in ``folder`` with that
    grid (``[solver.rh]`` key; the zoo's configs name their robots, so no relative path breaks)."""
    robot, task = robot_and_task(path)
    row = {"config": str(path), "robot": robot, "task": task}
    source = path
    if grid is not None or robust_model is not None or nominal_weight is not None or policy is not None:
        text = path.read_text(encoding="utf-8")
        text = text if grid is None else with_grid(text, grid)
        text = text if robust_model is None else with_key(text, "solver.rh", "robust_model", f'"{robust_model}"')
        text = text if nominal_weight is None else with_key(text, "solver.rh", "nominal_weight", repr(nominal_weight))
        text = text if policy is None else with_key(text, "solver.rh", "policy", f'"{policy}"')
        source = folder / path.name
        source.write_text(text, encoding="utf-8")
    t0 = time.perf_counter()
    try:
        row["report"] = plan(source, folder / f"{path.stem}.npz", force=True)
    except RhDdpError as exc:  # a refused config: its one sentence
        row["error"] = str(exc)
    except Exception as exc:  # noqa: BLE001 — a crash of one task is a row, not the end of the zoo
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["time_s"] = time.perf_counter() - t0
    return row


def _ratio(new: float, old: float) -> str:
    return f"{100 * (new - old) / abs(old):+.1f}%" if old else "—"


COLUMNS = (("robot", 18), ("task", 7), ("HS status", 22), ("it", 3), ("falls", 7), ("worst", 8), ("nominal", 8),
           ("RH status", 35), ("it", 3), ("falls", 7), ("worst", 8), ("nominal", 8), ("RH/HS worst", 11),
           ("RH/HS nom.", 11), ("HS/bound", 8), ("RH/bound", 8), ("RH policy", 10), ("time [s]", 8))


def format_row(row: dict) -> str:
    cells = [row["robot"], row["task"]]
    if "error" in row:
        return "  ".join(f"{c:<{w}}" for c, (_, w) in zip(cells, COLUMNS)) + f"  error: {row['error']}"
    report = row["report"]
    results, points = report["results"], report["problem"]["grid_points"]
    for method, _ in METHODS:
        r = results[method]
        falls = f"{r['falls']}/{points}" if "falls" in r else "—"
        cells += [short_message(r), str(r["iterations"]), falls, f"{r['worst_cost']:.4g}", f"{r['nominal_cost']:.4g}"]
    hs, rh = results["hs-ddp"], results["rh-ddp"]
    cells += [_ratio(rh["worst_cost"], hs["worst_cost"]), _ratio(rh["nominal_cost"], hs["nominal_cost"])]
    cells += [f"{results[m]['bound_ratio']:.4f}" if "bound_ratio" in results[m] else "—" for m, _ in METHODS]
    cells.append(rh.get("policy", "trajectory"))  # one trajectory with gains, or adapting to the impact
    cells.append(f"{row['time_s']:.1f}")
    return "  ".join(f"{c:<{w}}" if i < 2 or "status" in COLUMNS[i][0] else f"{c:>{w}}"
                     for i, (c, (_, w)) in enumerate(zip(cells, COLUMNS)))


def format_table(rows: list[dict], total_s: float, grid: int | None) -> str:
    head = "  ".join(f"{name:<{w}}" if i < 2 or "status" in name else f"{name:>{w}}"
                     for i, (name, w) in enumerate(COLUMNS))
    lines = [head, "-" * len(head)] + [format_row(r) for r in rows]
    grids = sorted({r["report"]["problem"]["grid_points"] for r in rows if "report" in r})
    lines += ["", f"{len(rows)} configs ({sum('error' in r for r in rows)} errors), grid "
              + (f"{grid} x {grid}" if grid else "of each config") + f" ({', '.join(map(str, grids))} points); "
              f"RH/HS: RH-DDP's worst case and nominal cost against HS-DDP's; x/bound: the worst case over the lower "
              f"bound on any policy's; total {total_s:.0f} s"]
    return "\n".join(lines)


#: The limits table's columns: {report field: (title, format)}, each the worst value over every point the
#: verification over D tried (``results.<method>.limits``); "—" where the limit is not in force.
LIMITS = {"max_torque_ratio": ("|u|/lim", ".3g"), "max_joint_speed_ratio": ("|v|/lim", ".3g"),
          "min_normal_force": ("min f_n [N]", ".3g"), "max_friction_ratio": ("|f_t|/μf_n", ".3g"),
          "max_touchdown_speed": ("td [m/s]", ".2f")}


def format_limits_table(rows: list[dict]) -> str:
    """One row per config: each method's worst use of every limit over the points its verification tried, and
    how many points that was."""
    head = [f"{'robot':<18}", f"{'task':<7}"]
    for _, short in METHODS:
        head += [f"{short + ' ' + title:>{max(len(short + ' ' + title), 9)}}" for title, _ in LIMITS.values()]
        head.append(f"{short + ' points':>9}")
    lines = ["  ".join(head), "-" * len("  ".join(head))]
    for row in rows:
        if "error" in row:
            continue
        cells = [f"{row['robot']:<18}", f"{row['task']:<7}"]
        for method, short in METHODS:
            r = row["report"]["results"][method]
            limits, in_force = r.get("limits", {}), r.get("limits", {}).get("limits_in_force", [])
            for (name, (title, spec)), width in zip(LIMITS.items(), (len(h) for h in head[len(cells):])):
                value = limits.get(name)
                text = "—" if value is None or name not in in_force else format(value, spec)
                cells.append(f"{text:>{width}}")
            cells.append(f"{r.get('verified_worst', {}).get('points_tried', '—')!s:>9}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.zoo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", help="plan only the configs whose file name contains PATTERN")
    parser.add_argument("--json", metavar="FILE", help="write every report (or error) to FILE")
    parser.add_argument("--grid", type=int, metavar="N", help="evaluate on an N x N grid instead of each config's")
    parser.add_argument("--robust-model", choices=ROBUST_MODELS,
                        help="plan RH-DDP with this [solver.rh] robust_model instead of each config's (\"lse\": the "
                             "paper's log-sum-exp)")
    parser.add_argument("--nominal-weight", type=float, metavar="W",
                        help="plan RH-DDP with [solver.rh] nominal_weight = W (in [0, 1)): (1 - W) x the worst case "
                             "+ W x the nominal cost")
    parser.add_argument("--policy", choices=POLICIES,
                        help="plan RH-DDP with this [solver.rh] policy instead of the default \"auto\" "
                             "(\"trajectory\": the paper's one trajectory with gains; \"adaptive\": one post-impact "
                             "law per vertex, blended by the measured post-impact state)")
    parser.add_argument("configs", nargs="*", type=Path, metavar="CONFIG",
                        help="plan these configs instead of examples/zoo's")
    args = parser.parse_args(argv)
    if args.grid is not None and args.grid < 2:
        parser.error("--grid must be at least 2 (the vertices of D)")
    paths = sorted(p for p in (args.configs or ZOO.glob("*.toml")) if args.only is None or args.only in p.name)
    if not paths:
        parser.error(f"no config in {ZOO} matches {args.only!r}")
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="rh-ddp-zoo.") as folder:
        for path in paths:
            rows.append(plan_one(path, args.grid, Path(folder), args.robust_model, args.nominal_weight, args.policy))
            print(f"{path.name}: {rows[-1]['time_s']:.1f} s" + (" (error)" if "error" in rows[-1] else ""),
                  file=sys.stderr, flush=True)
    total = time.perf_counter() - t0
    print(format_table(rows, total, args.grid))
    print("\nThe limits, each method's worst over every point its verification over D tried (the statuses above "
          "judge them):\n")
    print(format_limits_table(rows))
    if args.json:
        for row in rows:  # the result files were temporary
            row.get("report", {}).pop("out", None)
        Path(args.json).write_text(json.dumps({"rows": rows, "total_time_s": total}, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
