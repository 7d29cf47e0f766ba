"""The ``rh-ddp`` command.

``rh-ddp demo double-integrator [--x0 PX VX] [--beta tight|paper] [--alpha0 A] [--alpha-growth G] [--max-iter N]
[--out DIR] [--json] [--verbose]``

``rh-ddp demo walker [--scenario paper|swing] [--beta-scale fixed|adaptive] [--max-iter N] [--meshcat]
[--html FILE] [--out DIR] [--json] [--verbose]``

``rh-ddp plan CONFIG.toml --out RESULT.npz [--json] [--html FILE] [--verbose] [--force]``

``rh-ddp show RESULT.npz [--html FILE]``

With ``--json`` exactly one JSON object goes to stdout (DESIGN.md's contract); the iteration log and notes go to
stderr. A user error (bad arguments, bad input) prints one line on stderr and exits with status 2, without a
traceback and without writing anything.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .errors import RhDdpError

EXIT_USAGE = 2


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


def _output_dir(text: str) -> Path:
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a directory")
    return path


def _html_file(text: str) -> Path:
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, not a file name")
    if not path.parent.is_dir() and str(path.parent) not in ("", "."):
        raise argparse.ArgumentTypeError(f"the folder {path.parent} does not exist")
    return path


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rh-ddp", description="Robust Hybrid DDP: robust motions through uncertain impacts.")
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
    _common_output_args(di, "rh-ddp-output/double-integrator")

    wk = demos.add_parser("walker", help="the paper's two-link walker through an uncertain impact (section 5.2)")
    wk.add_argument("--scenario", choices=("paper", "swing"), default="paper",
                    help="paper: from one step before the impact (m = 1), as in the paper; swing: from mid-swing, "
                         "0.45 s before a touchdown held by a switching-surface constraint")
    wk.add_argument("--max-iter", type=_non_negative_int, default=200, help="iteration cap (default 200)")
    wk.add_argument("--beta-scale", choices=("fixed", "adaptive"), default=None,
                    help="RH-DDP's beta: fixed (the paper's over-approximation) or adaptive (SolverOptions.adaptive_beta); "
                         "default: fixed for paper, adaptive for swing")
    wk.add_argument("--meshcat", action="store_true",
                    help="animate both gaits under every vertex in a live Meshcat viewer on 127.0.0.1 (Ctrl-C stops)")
    wk.add_argument("--html", type=_html_file, metavar="FILE",
                    help="write the animation as one self-contained HTML file that plays offline")
    _common_output_args(wk, "rh-ddp-output/walker")

    pl = sub.add_parser("plan", help="plan a robust motion for the task a TOML config describes")
    pl.add_argument("config", type=Path, metavar="CONFIG.toml", help="the task (see the README for every key)")
    pl.add_argument("--out", type=Path, required=True, metavar="RESULT.npz", help="where to write the result file")
    pl.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    pl.add_argument("--html", type=_html_file, metavar="FILE", help="also write the animation as one HTML file")
    pl.add_argument("--verbose", action="store_true", help="iteration log on stderr")
    pl.add_argument("--force", action="store_true", help="overwrite an existing result or HTML file")

    sh = sub.add_parser("show", help="animate a saved result (live viewer on 127.0.0.1, or --html FILE)")
    sh.add_argument("result", type=Path, metavar="RESULT.npz")
    sh.add_argument("--html", type=_html_file, metavar="FILE",
                    help="write one self-contained HTML file instead of serving live")
    return parser


def _common_output_args(p: argparse.ArgumentParser, default_out: str) -> None:
    p.add_argument("--out", type=_output_dir, default=Path(default_out),
                   help=f"folder for the figures (default ./{default_out})")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    p.add_argument("--verbose", action="store_true", help="iteration log on stderr")


def _run_double_integrator(args) -> tuple[dict, str]:
    from .demos import double_integrator as demo
    from .double_integrator import DEFAULT_X0

    report = demo.run(x0=tuple(args.x0) if args.x0 else DEFAULT_X0, beta_rule=args.beta, alpha0=args.alpha0,
                      alpha_growth=args.alpha_growth, max_iter=args.max_iter, out_dir=args.out, verbose=args.verbose)
    return report, demo.format_report(report)


def _run_walker(args) -> tuple[dict, str]:
    from .demos import walker as demo

    animate = args.meshcat or args.html is not None
    adaptive = None if args.beta_scale is None else args.beta_scale == "adaptive"
    report = demo.run(scenario=args.scenario, max_iter=args.max_iter, out_dir=args.out, verbose=args.verbose,
                      keep_results=animate, adaptive_beta=adaptive)
    if animate:
        from .viz import meshcat as viz

        problem, results = report.pop("_problem"), report.pop("_results")
        vis = viz.animate_results(problem, results)
        if args.html is not None:
            report["html"] = str(viz.write_html(args.html, vis, title="rh-ddp: two-link walker, HS-DDP and RH-DDP"))
        if args.meshcat:
            report["_serve"] = vis  # served after the report is printed, until Ctrl-C
    return report, demo.format_report(report) + (f"\nanimation: {report['html']}" if "html" in report else "")


DEMOS = {"double-integrator": _run_double_integrator, "walker": _run_walker}


def _run_plan(args) -> tuple[dict, str]:
    from . import plan

    report = plan.plan(args.config, args.out, force=args.force, html=args.html, verbose=args.verbose)
    return report, plan.format_plan_report(report)


def _run_show(args) -> tuple[dict, str]:
    from . import plan

    report = plan.show(args.result, html=args.html, live=args.html is None)
    text = f"animation: {report['html']}" if report.get("html") else "viewer stopped"
    return {"html": report.get("html")}, text


def _dispatch(args) -> tuple[dict, str]:
    if args.command == "demo":
        return DEMOS[args.demo](args)
    return {"plan": _run_plan, "show": _run_show}[args.command](args)


def _json_safe(obj):
    """NaN and Inf are not JSON: a failed solve's infinite cost is reported as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        report, text = _dispatch(args)
    except UsageError as exc:
        print(f"{exc}", file=sys.stderr)  # already "rh-ddp <command>: <what is wrong>"
        return EXIT_USAGE
    except RhDdpError as exc:
        print(f"rh-ddp: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("rh-ddp: interrupted", file=sys.stderr)
        return 130
    live = report.pop("_serve", None)
    if getattr(args, "json", False):
        json.dump(_json_safe(report), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(text)
    if live is not None:
        from .viz import meshcat as viz

        sys.stdout.flush()
        viz.serve(live)  # prints its 127.0.0.1 URL on stderr; returns on Ctrl-C
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
