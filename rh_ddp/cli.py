"""The ``rh-ddp`` command.

``rh-ddp demo double-integrator [--x0 PX VX] [--beta tight|paper] [--alpha0 A] [--alpha-growth G] [--max-iter N] [--u-max U]
[--robust-model epigraph|lse] [--reset-steps M1 [M2 ...]] [--out DIR] [--json] [--verbose] [--quiet]``

``rh-ddp demo walker [--scenario paper|swing|steps|terrain] [--steps K] [--scenarios all|active] [--beta-scale fixed|adaptive] [--max-iter N] [--u-max U]
[--meshcat] [--html FILE] [--force] [--out DIR] [--json] [--verbose] [--quiet]``

``rh-ddp plan CONFIG.toml --out RESULT.npz [--json] [--html FILE [--forces] [--layout overlay|grid]] [--verbose] [--force] [--quiet]``

``rh-ddp show RESULT.npz [--html FILE] [--forces | --simulation S.npz] [--layout overlay|grid] [--force]``

``rh-ddp simulate RESULT.npz [--engine mujoco] [--grid N] [--terrain-offset=H1,H2,...] [--out S.npz] [--html FILE
[--layout overlay|grid]] [--model-tolerance TOL] [--force] [--json] [--quiet]`` (:mod:`rh_ddp.sim`; needs the ``sim`` extra)

``rh-ddp batch CONFIG.toml [CONFIG.toml ...] --out DIR [--sweep KEY=V1,V2,...] [--workers N] [--scheduler ADDRESS]
[--simulate [--model-tolerance TOL]] [--force] [--json] [--quiet]`` (:mod:`rh_ddp.batch`)

On a terminal, the long work shows its progress on stderr (:mod:`rh_ddp.progress`); ``--quiet``, ``--json`` and
``--verbose`` turn it off (``--verbose`` prints the iteration log instead).

With ``--json`` exactly one JSON object goes to stdout (docs/cli.md's JSON contract); the iteration log and notes go to
stderr. A user error (bad arguments, bad input) prints one line on stderr and exits with status 2, without a
traceback and without writing anything. A check meant for the input that trips on a value rh-ddp computed itself,
after the input was checked (a bug of the package's: :class:`rh_ddp.errors.InternalError`), prints one line that
says so and exits with status 70 (``EXIT_INTERNAL``, sysexits' EX_SOFTWARE), writing nothing.

Files (:mod:`rh_ddp.outputs`, one rule for all): every output path is checked before any work; every file is
written to a temporary file and the files of a run are published together at the end, or none of them. A result
or HTML file that exists (even as a symbolic link) is kept unless ``--force``, which replaces it (a link itself,
never its target); the figures in a demo's ``--out`` folder are the demo's own and replaced on every run. A full
disk or an unwritable folder is one line, exit status 2, nothing left behind.

A config with ``[contacts] ground_offset`` (a ground of uncertain height) is planned by the events layer
(:mod:`rh_ddp.events.plan`: the nominal and RH-terrain plans, the touchdown triggered by the contact), and ``rh-ddp
simulate`` of its result file replays those plans in MuJoCo (:mod:`rh_ddp.events.simulate`).

A failed solve still reports: the statuses are printed, and a figure that cannot be drawn is skipped with a note
(``figures_skipped`` in the JSON). A plan that is not ``converged`` — a solve that did not converge, a limit that
breaks or a rollout that falls anywhere the verification over D tried (:mod:`rh_ddp.verify`) — writes its result
file and report as any plan does, then exits with status 3 (``EXIT_NOT_CONVERGED``); so does ``rh-ddp batch`` when
one of its tasks is not converged or failed.

SIGINT, SIGTERM, SIGHUP and SIGQUIT remove the temporary files and exit with
128 + the signal's number after one line ("rh-ddp: interrupted (SIGTERM)"). A closed stdout pipe (``| head``)
ends quietly with status 141, like Unix tools killed by SIGPIPE; stdout that cannot be written (``> /dev/full``)
is one line and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import warnings
from pathlib import Path

from . import progress
from .errors import InternalError, RhDdpError
from .outputs import TERMINATION_SIGNALS, json_safe
from .solvers.options import ROBUST_MODELS, SCENARIOS

EXIT_USAGE = 2
#: A plan that was written but is not converged (a solve failed, a limit broke, a rollout fell), or a batch with
#: such a task or a failed one: the report and files are written all the same.
EXIT_NOT_CONVERGED = 3
#: A bug of rh-ddp's, not of the input (rh_ddp.errors.InternalError): one line, nothing written.
EXIT_INTERNAL = 70
EXIT_BROKEN_PIPE = 128 + getattr(signal, "SIGPIPE", 13)  # what a shell reports for a tool killed by SIGPIPE


class UsageError(RhDdpError):
    """A command-line argument is malformed."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit status 2 (argparse prints the usage too)."""

    def error(self, message):  # noqa: D401 - argparse's hook
        raise UsageError(f"{self.prog}: {message}")


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def _positive_float(text: str) -> float:
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _worker_count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of workers >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of workers >= 1, got {text}")
    return value


def _step_count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of steps >= 2, got {text!r}") from None
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be a whole number of steps >= 2, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rh-ddp", description="Robust Hybrid DDP: robust motions through uncertain impacts.")
    parser.add_argument("--version", action="version", version=_version_text(),
                        help="print rh-ddp's version and those of the libraries it computes with, then exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo", help="reproduce the paper's examples (HS-DDP against RH-DDP)")
    demos = demo.add_subparsers(dest="demo", required=True, parser_class=_Parser)

    di = demos.add_parser("double-integrator", help="the paper's linear example (section 5.1)")
    di.add_argument("--x0", nargs=2, type=_finite_float, metavar=("PX", "VX"), default=None,
                    help="initial position and velocity (default -0.4162 -1.2591)")
    di.add_argument("--beta", choices=("tight", "paper"), default="tight",
                    help="beta rule at the reset: the exact condition (tight, default) or eq. (24) (paper)")
    di.add_argument("--alpha0", type=_positive_float, default=1.0, help="initial LSE tightness alpha (default 1)")
    di.add_argument("--alpha-growth", type=_positive_float, default=10.0,
                    help="alpha annealing factor, > 1 (default 10)")
    di.add_argument("--max-iter", type=_non_negative_int, default=200, help="iteration cap (default 200)")
    di.add_argument("--u-max", type=_positive_float, default=None, metavar="U",
                    help="control limit |u_k| <= U for both methods (Box-DDP); RH-DDP then starts from HS-DDP's plan")
    di.add_argument("--robust-model", choices=ROBUST_MODELS, default=ROBUST_MODELS[0],
                    help="how RH-DDP takes the worst case over one reset's vertices: the minimax SQP of the scenario "
                         "tree (epigraph, default) or the paper's log-sum-exp (lse, which --beta, --alpha0 and "
                         "--alpha-growth tune); several resets always take the epigraph")
    di.add_argument("--reset-steps", nargs="+", type=_non_negative_int, default=None, metavar="M",
                    help="the steps of the resets, increasing, each with its own d in [-0.5, 0.5] (default: one at "
                         "800); with several, RH-DDP plans over their scenario tree")
    _common_output_args(di, "rh-ddp-output/double-integrator")

    wk = demos.add_parser("walker", help="the paper's two-link walker through an uncertain impact (section 5.2)")
    wk.add_argument("--scenario", choices=("paper", "swing", "steps", "terrain"), default="paper",
                    help="paper: from one step before the impact (m = 1), as in the paper; swing: from mid-swing, "
                         "0.45 s before a touchdown held by a switching-surface constraint; steps: K consecutive "
                         "steps from there, each heel strike with its own disturbance; terrain: from mid-swing onto "
                         "ground of uncertain height (+-1 cm), the heel strike where the foot meets it")
    wk.add_argument("--steps", type=_step_count, default=None, metavar="K",
                    help="with --scenario steps: the number of steps (uncertain heel strikes), K >= 2 (default 2); "
                         "the closed loop is evaluated on 3^(2K) points (K = 2 takes some 25 s with the compiled "
                         "contact node)")
    wk.add_argument("--scenarios", choices=SCENARIOS, default=None,
                    help="with --scenario steps: RH-DDP's scenario tree over every leaf (all, the default) or over "
                         "the leaves that decide the worst case, added round by round (active: "
                         "rh_ddp.solvers.active_leaves; K = 4 in about a minute)")
    wk.add_argument("--max-iter", type=_non_negative_int, default=200, help="iteration cap (default 200)")
    wk.add_argument("--u-max", type=_positive_float, default=None, metavar="U",
                    help="torque limit |u_j| <= U N·m on both joints for both methods (Box-DDP; paper and swing)")
    wk.add_argument("--beta-scale", choices=("fixed", "adaptive"), default=None,
                    help="RH-DDP's beta: fixed (the paper's over-approximation) or adaptive (SolverOptions.adaptive_beta); "
                         "default: fixed for paper, adaptive for swing")
    wk.add_argument("--meshcat", action="store_true",
                    help="animate both gaits under every vertex in a live Meshcat viewer on 127.0.0.1 (Ctrl-C stops)")
    wk.add_argument("--html", type=Path, metavar="FILE",
                    help="write the animation as one self-contained HTML file that plays offline")
    wk.add_argument("--force", action="store_true", help="overwrite an existing HTML file")
    _common_output_args(wk, "rh-ddp-output/walker")

    pl = sub.add_parser("plan", help="plan a robust motion for the task a TOML config describes")
    pl.add_argument("config", type=Path, metavar="CONFIG.toml", help="the task (docs/config.md lists every key)")
    pl.add_argument("--out", type=Path, required=True, metavar="RESULT.npz", help="where to write the result file")
    pl.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    pl.add_argument("--html", type=Path, metavar="FILE", help="also write the animation as one HTML file")
    pl.add_argument("--forces", action="store_true",
                    help="with --html: draw the contact forces as arrows (the result file holds them anyway)")
    _layout_arg(pl)
    pl.add_argument("--verbose", action="store_true", help="iteration log on stderr")
    pl.add_argument("--force", action="store_true", help="overwrite an existing result or HTML file")
    _quiet_arg(pl)

    ba = sub.add_parser("batch", help="plan many configs, and a sweep of one key, on every core or a Dask cluster")
    ba.add_argument("configs", nargs="+", type=Path, metavar="CONFIG.toml", help="the tasks (as for rh-ddp plan)")
    ba.add_argument("--sweep", metavar="KEY=V1,V2,...",
                    help="plan each config with its KEY (a dotted config key, e.g. solver.max_iter, or "
                         "disturbance.scale, which multiplies the box D) set to each value in turn")
    ba.add_argument("--out", type=Path, required=True, metavar="DIR",
                    help="folder of the result files (one a task), the summary and the trade-off figure")
    ba.add_argument("--workers", type=_worker_count, default=None, metavar="N",
                    help="local worker processes (default: every core; 1: one task after the other here)")
    ba.add_argument("--scheduler", metavar="ADDRESS",
                    help="run the tasks on the Dask cluster of this scheduler (tcp://host:8786; needs "
                         "rh-ddp[cluster] and a DIR every worker can write)")
    ba.add_argument("--force", action="store_true",
                    help="plan again the tasks whose result files exist, replacing them (default: skip them)")
    ba.add_argument("--simulate", action="store_true",
                    help="also replay each plan in MuJoCo as rh-ddp simulate does, into DIR/<task>.sim.npz "
                         "(needs rh-ddp[sim])")
    _model_tolerance_arg(ba)
    ba.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    _quiet_arg(ba)

    sh = sub.add_parser("show", help="animate a saved result (live viewer on 127.0.0.1, or --html FILE)")
    sh.add_argument("result", type=Path, metavar="RESULT.npz")
    sh.add_argument("--html", type=Path, metavar="FILE",
                    help="write one self-contained HTML file instead of serving live")
    sh.add_argument("--forces", action="store_true",
                    help="draw the contact forces the result file holds as arrows from the feet")
    sh.add_argument("--simulation", type=Path, metavar="S.npz",
                    help="also draw the MuJoCo rollouts of this file of rh-ddp simulate --out beside the plan's")
    _layout_arg(sh)
    sh.add_argument("--force", action="store_true", help="overwrite an existing HTML file")
    _simulate_parser(sub)
    return parser


def _version_text() -> str:
    """``rh-ddp X.Y.Z`` and the versions of Pinocchio and NumPy (what a bug report needs), read without importing
    the libraries themselves (``--version`` stays instant)."""
    from importlib import metadata

    from . import __version__

    def version(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    return f"rh-ddp {__version__} (Pinocchio {version('pin')}, NumPy {version('numpy')})"


def _simulate_parser(sub) -> None:
    si = sub.add_parser("simulate", help="replay a plan's stored policies in MuJoCo over D and terrain offsets")
    si.add_argument("result", type=Path, metavar="RESULT.npz", help="a result file of rh-ddp plan")
    si.add_argument("--engine", default="mujoco", help="the simulator (mujoco)")
    si.add_argument("--grid", type=int, default=None, metavar="N",
                    help="points per axis of D (default: the plan's [evaluation] grid)")
    si.add_argument("--terrain-offset", default=None, metavar="H1,H2,...",
                    help="also run with the ground raised by each H (m; negative: lowered; write "
                         "--terrain-offset=-0.01,0.01 when the first is negative)")
    si.add_argument("--out", type=Path, metavar="S.npz", help="write every trajectory and the report there")
    si.add_argument("--html", type=Path, metavar="FILE", help="the MuJoCo rollouts animated beside the plan's")
    _model_tolerance_arg(si)
    _layout_arg(si)
    si.add_argument("--force", action="store_true", help="overwrite an existing output file")
    si.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    _quiet_arg(si)


def _model_tolerance_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model-tolerance", type=float, default=None, metavar="TOL",
                   help="how far (relative) MuJoCo's model of the URDF may differ from the plan's Pinocchio model "
                        "(mass, centre of mass, mass matrix, feet, accelerations; default 1e-8, at most 0.05): for "
                        "a model loaded with a small known defect; the report holds the differences measured")


def _layout_arg(p: argparse.ArgumentParser) -> None:
    from .viz.layout import DEFAULT_LAYOUT, LAYOUTS

    p.add_argument("--layout", choices=LAYOUTS, default=None,
                   help=f"the animation's layout: overlay (every case of a method at one place, with its base and feet "
                        f"paths) or grid (one column per case); default {DEFAULT_LAYOUT}")


def _page_layout(args, command: str):
    """The block in which the animation is drawn in ``args.layout`` (checked: it needs an animation to apply to)."""
    from .viz.layout import page_layout

    if args.layout is not None and args.html is None and command != "show":
        raise UsageError(f"rh-ddp {command}: --layout is the animation's: give --html FILE too")
    return page_layout(args.layout)


def _common_output_args(p: argparse.ArgumentParser, default_out: str) -> None:
    p.add_argument("--out", type=Path, default=Path(default_out),
                   help=f"folder for the figures, created if missing; its figures are replaced on every run "
                        f"(default ./{default_out})")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    p.add_argument("--verbose", action="store_true", help="iteration log on stderr")
    _quiet_arg(p)


def _quiet_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true",
                   help="no progress display on stderr (it shows only on a terminal, and never with --json or "
                        "--verbose)")


def _run_double_integrator(args) -> tuple[dict, str]:
    from .demos import double_integrator_demo as demo
    from .double_integrator import DEFAULT_X0, HORIZON, double_integrator_problem

    steps = args.reset_steps
    if steps is not None:
        if any(not 0 < m < HORIZON - 1 for m in steps):
            raise UsageError(f"rh-ddp demo double-integrator: --reset-steps: each step must lie in 1..{HORIZON - 2} "
                             f"(the horizon has {HORIZON} nodes), got {' '.join(map(str, steps))}")
        if any(b <= a for a, b in zip(steps, steps[1:])):
            raise UsageError(f"rh-ddp demo double-integrator: --reset-steps must be increasing, got "
                             f"{' '.join(map(str, steps))}")

    _check_demo_fits(double_integrator_problem(tuple(args.x0) if args.x0 else DEFAULT_X0, u_max=args.u_max,
                                               reset_steps=steps),
                     demo.grid_points(1 if steps is None else len(steps)),
                     "rh-ddp demo double-integrator" + ("" if steps is None else
                                                        f": --reset-steps with {len(steps)} resets"))
    report = demo.run(x0=tuple(args.x0) if args.x0 else DEFAULT_X0, beta_rule=args.beta, alpha0=args.alpha0,
                      alpha_growth=args.alpha_growth, max_iter=args.max_iter, out_dir=args.out, verbose=args.verbose,
                      u_max=args.u_max, reset_steps=steps, robust_model=args.robust_model)
    return report, demo.format_report(report)


def _run_walker(args) -> tuple[dict, str]:
    from .demos import walker_demo as demo

    if args.steps is not None and args.scenario != "steps":
        raise UsageError(f"rh-ddp demo walker: --steps {args.steps} is for --scenario steps (consecutive uncertain "
                         f"heel strikes), not --scenario {args.scenario}")
    if args.scenarios is not None and args.scenario != "steps":
        raise UsageError(f"rh-ddp demo walker: --scenarios {args.scenarios} is for --scenario steps (several "
                         f"uncertain heel strikes: a scenario tree), not --scenario {args.scenario}")
    if args.scenario == "steps" and args.beta_scale is not None:
        raise UsageError("rh-ddp demo walker: --beta-scale does not apply to --scenario steps (its RH-DDP, the "
                         "scenario tree's minimax SQP, has no beta)")
    if args.scenario == "terrain":
        unused = [flag for flag, value in (("--beta-scale", args.beta_scale), ("--meshcat", args.meshcat or None))
                  if value is not None]
        if unused:
            raise UsageError(f"rh-ddp demo walker: {unused[0]} does not apply to --scenario terrain (its plans are "
                             f"event-triggered, planned by the comb-tree solver; --html writes their animation)")
        report = demo.run(scenario="terrain", max_iter=args.max_iter, out_dir=args.out, u_max=args.u_max,
                          html=args.html, force=args.force)
        return report, demo.format_report(report)
    adaptive = None if args.beta_scale is None else args.beta_scale == "adaptive"
    problem = demo.make_walker(args.scenario, args.steps, args.u_max)
    _check_demo_fits(problem, demo.grid_points(problem),
                     f"rh-ddp demo walker --scenario {args.scenario}"
                     + ("" if args.steps is None else f" --steps {args.steps}"))
    report = demo.run(scenario=args.scenario, max_iter=args.max_iter, out_dir=args.out, verbose=args.verbose,
                      adaptive_beta=adaptive, html=args.html, force=args.force, keep_animation=args.meshcat,
                      steps=args.steps, u_max=args.u_max, scenarios=args.scenarios or SCENARIOS[0])
    vis = report.pop("_animation", None)
    if vis is not None:
        report["_serve"] = vis  # served after the report is printed, until Ctrl-C
    return report, demo.format_report(report)


def _check_demo_fits(problem, grid: int, what: str) -> None:
    """The memory check of every plan (:func:`rh_ddp.resources.check_fits`) for a demo's problem, before it solves."""
    from . import resources

    resources.check_fits(resources.problem_size(problem, grid), what)


DEMOS = {"double-integrator": _run_double_integrator, "walker": _run_walker}


def _run_plan(args) -> tuple[dict, str]:
    from . import plan

    if args.forces and args.html is None:
        raise UsageError("rh-ddp plan: --forces draws the contact forces in the animation: give --html FILE too")
    terrain = _run_terrain_plan(args)  # [contacts] ground_offset: the events layer plans it
    if terrain is not None:
        return terrain
    with _page_layout(args, "plan"):
        report = plan.plan(args.config, args.out, force=args.force, html=args.html, verbose=args.verbose,
                           forces=args.forces)
    return report, plan.format_plan_report(report)


def _run_terrain_plan(args) -> tuple[dict, str] | None:
    """``rh-ddp plan`` of a config with ``[contacts] ground_offset`` (:mod:`rh_ddp.events.plan`), or None for any
    other config (read only to tell: the fixed-step plan reads it again)."""
    import tomllib

    from .config import read_config_text

    try:
        doc = tomllib.loads(read_config_text(args.config))
    except (RhDdpError, tomllib.TOMLDecodeError, ValueError):
        return None  # the fixed-step plan says what is wrong with it
    if not isinstance(doc.get("contacts"), dict) or "ground_offset" not in doc["contacts"]:
        return None
    if args.html is not None or args.layout is not None:
        raise UsageError("rh-ddp plan: --html, --forces and --layout are not built for an event-triggered plan (a "
                         "config with [contacts] ground_offset); leave them out")
    from .events.plan import plan_terrain_config
    from .events.plan_report import format_terrain_report

    report = plan_terrain_config(args.config, args.out, force=args.force)
    return report, format_terrain_report(report)


def _run_show(args) -> tuple[dict, str]:
    from . import plan

    with _page_layout(args, "show"):
        report = plan.show(args.result, html=args.html, live=args.html is None, force=args.force,
                           forces=args.forces, simulation=args.simulation)
    text = f"animation: {report['html']}" if report.get("html") else "viewer stopped"
    return {"html": report.get("html")}, text


def _run_batch(args) -> tuple[dict, str]:
    from . import batch
    from .sweep import parse_sweep

    if args.scheduler is not None and args.workers is not None:
        raise UsageError("rh-ddp batch: --workers is for a local batch; on a cluster the scheduler's workers run "
                         "the tasks (leave out one of --workers and --scheduler)")
    sweep = parse_sweep(args.sweep) if args.sweep is not None else None
    summary = batch.run_batch(args.configs, args.out, sweep=sweep, workers=args.workers, scheduler=args.scheduler,
                              force=args.force, simulate=args.simulate, model_tolerance=args.model_tolerance)
    return summary, batch.format_summary(summary)


def _run_simulate(args) -> tuple[dict, str]:
    from .sim.replay import parse_offsets, simulate

    offsets = parse_offsets(args.terrain_offset)
    from .events.result_file import is_event_plan_file

    if is_event_plan_file(args.result):  # an event-triggered plan's (rh_ddp.events.simulate)
        from .events.simulate import format_event_simulation, simulate_event_plan

        if args.layout is not None:
            raise UsageError("rh-ddp simulate: --layout is the animation's, not built for an event-triggered plan")
        report = simulate_event_plan(args.result, engine=args.engine, terrain_offsets=offsets, grid=args.grid,
                                     out=args.out, html=args.html, model_tolerance=args.model_tolerance)
        return report, format_event_simulation(report)
    with _page_layout(args, "simulate"):
        report, _ = simulate(args.result, engine=args.engine, grid=args.grid, terrain_offsets=offsets,
                             out=args.out, html=args.html, force=args.force, model_tolerance=args.model_tolerance)
    from .sim.report import format_report

    return report, format_report(report)


def _dispatch(args) -> tuple[dict, str]:
    if args.command == "demo":
        return DEMOS[args.demo](args)
    return {"plan": _run_plan, "show": _run_show, "batch": _run_batch, "simulate": _run_simulate}[args.command](args)


class Terminated(BaseException):
    """A termination signal (SIGTERM, SIGHUP, SIGQUIT) arrived: raised like KeyboardInterrupt for SIGINT, so that
    every ``finally`` and cleanup on the way out runs (the temporary files of :mod:`rh_ddp.outputs`)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _signals_raise():
    """Turn the termination signals into exceptions for the duration of a command: SIGINT into KeyboardInterrupt,
    the others into :class:`Terminated`, raised at a safe point (:mod:`rh_ddp.safe_signals`: never inside numba's
    compiler). Signals a parent chose to ignore (``nohup`` and SIGHUP) stay ignored, and the previous handlers come
    back afterwards."""
    import threading

    from .safe_signals import DeferredRaise

    previous = {}

    def ignore_repeats():  # the first signal interrupts the run; a repeated one must not cut its cleanup
        for caught in previous:
            signal.signal(caught, signal.SIG_IGN)

    def exception(signum):
        return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)

    on_signal = DeferredRaise(exception, ignore_repeats)
    if threading.current_thread() is threading.main_thread():  # (only the main thread may set handlers)
        for signum in TERMINATION_SIGNALS:
            if signal.getsignal(signum) in (signal.SIG_DFL, signal.default_int_handler):
                previous[signum] = signal.signal(signum, on_signal)
    try:
        yield
    finally:
        on_signal.restore()
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's final flush of what could not be written does not
    fail again with a traceback (the Python documentation's recipe for SIGPIPE)."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _print_report(report: dict, text: str, as_json: bool) -> int:
    """Write the report to stdout and flush it here, where a closed pipe or a full device is handled."""
    if as_json:  # (the text report lists them itself)
        for name, reason in report.get("figures_skipped", {}).items():
            print(f"rh-ddp: note: {name} not drawn: {reason}", file=sys.stderr)
    try:
        if sys.stdout is None:
            raise OSError("standard output is closed")
        sys.stdout.write(json.dumps(json_safe(report), allow_nan=False) + "\n" if as_json else text + "\n")
        sys.stdout.flush()
    except BrokenPipeError:  # the reader left (| head): stop quietly, as Unix tools do
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        _silence_stdout()
        print(f"rh-ddp: error: could not write the report to standard output: {exc.strerror or exc}.",
              file=sys.stderr)
        return EXIT_USAGE
    return 0


def _run(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        display = progress.for_command(json=getattr(args, "json", False), quiet=getattr(args, "quiet", False),
                                       verbose=getattr(args, "verbose", False))
        with progress.showing(display):
            report, text = _dispatch(args)
    except UsageError as exc:
        print(f"{exc}", file=sys.stderr)  # already "rh-ddp <command>: <what is wrong>"
        return EXIT_USAGE
    except RhDdpError as exc:
        print(f"rh-ddp: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except InternalError as exc:
        print(f"rh-ddp: internal error: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    live = report.pop("_serve", None)
    status = _print_report(report, text, getattr(args, "json", False))
    if live is not None and status == 0:
        from .viz import meshcat as viz

        viz.serve(live)  # prints its 127.0.0.1 URL on stderr; returns on Ctrl-C
    if status == 0 and report.get("converged") is False:
        return EXIT_NOT_CONVERGED
    return status


def _say_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning on stderr as one line, without the package's file and line (a retired config key's names the
    config file and the key: solvers.options.retired)."""
    with contextlib.suppress(OSError, ValueError):
        print(f"rh-ddp: warning: {message}", file=sys.stderr if file is None else file)


def main(argv: list[str] | None = None) -> int:
    with _signals_raise(), warnings.catch_warnings():
        warnings.showwarning = _say_warning
        # a library's deprecation notice is for its developers, not for a command's user (as Python's own default)
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        try:
            return _run(argv)
        except KeyboardInterrupt:
            name, status = "SIGINT", 128 + signal.SIGINT
        except Terminated as exc:
            name, status = signal.Signals(exc.signum).name, 128 + exc.signum
        with contextlib.suppress(OSError, ValueError):
            print(f"rh-ddp: interrupted ({name})", file=sys.stderr)
        return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
