"""``python -m benchmarks``: every comparison in one process; a table on stdout, JSON, and the scaling plot.

1. Double integrator, HS-DDP (D = {0}), rh-ddp against Crocoddyl's SolverDDP on the same shooting problem
   (LQR nodes for running, reset and terminal; see crocoddyl_models). The costs must agree to 1e-8 relative.
2. Double integrator, RH-DDP: rh-ddp's complete robust solve against Crocoddyl's nominal solve. With ``--before DIR``
   (a checkout of an earlier version) that version's HS-DDP and RH-DDP solves are timed in the same rounds, in a
   child process (benchmarks.earlier_version), and must give the same worst costs and iteration counts.
3. Two-link walker: HS-DDP per iteration against Crocoddyl's SolverDDP on its own compiled contact and impulse
   models, and RH-DDP per iteration against HS-DDP (benchmarks.crocoddyl_walker).
4. Scaling: solve time against the horizon n (double integrator, m = 0.8 n) and against the number of vertices
   v = 2^nd (benchmarks.problems.box_problem), with one forward pass (rollout of all vertices) and one backward
   pass timed on their own.
5. First-call cost in a fresh process, empty and warm numba cache (benchmarks.compile_time).

Times are medians of repeated runs, the peers interleaved (benchmarks.timing); ratios are rh-ddp / Crocoddyl of
those medians, measured in this one process. The solves are timed in steady state (the objects alive after the
warm-up frozen out of the collections between rounds: benchmarks.timing.COLLECTIONS); the double integrator's are
timed again with each round after a full collection of the heap (every solve starting with cold caches).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from rh_ddp import SolverOptions, solve
from rh_ddp.rollout import LinearQuadraticRollout
from rh_ddp.solver import DDPSolver

from . import problems
from .timing import CLOCKS, interleaved_medians, paired_ratio_median

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Crocoddyl's OpenMP threads sleep at the end of a parallel region instead of spinning (libgomp's default spins for a
# while): a spinning thread of its multi-threaded configuration would take a core from whatever runs next in the
# interleaved rounds. Read when libgomp loads (the first Crocoddyl import, below); set it to override.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
COST_RTOL = 1e-8
#: issue 33's targets for the double integrator: HS-DDP's solve and the whole RH-DDP solve (14 iterations) against
#: Crocoddyl's nominal solve (the faster of its thread counts)
HS_TARGET, RH_TARGET = 0.5, 2.5
#: the paper's RH-DDP, whose speed these benchmarks measure (docs/performance.md)
LSE = SolverOptions(robust_model="lse")


def _versions() -> dict:
    import numba
    out = {"python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__,
           "platform": platform.platform(), "cpu_count": os.cpu_count(), "processor": platform.processor()}
    try:
        import crocoddyl
        out["crocoddyl"] = crocoddyl.__version__
    except ImportError:
        out["crocoddyl"] = None
    return out


def _crocs(problem) -> dict:
    """Crocoddyl's solver on the problem with its default OpenMP threads and with one thread."""
    from .crocoddyl_models import CrocoddylDDP, lq_shooting_problem
    default = CrocoddylDDP(lq_shooting_problem(problem))
    out = {f"crocoddyl_{default.nthreads}t": default}
    if default.nthreads != 1:
        out["crocoddyl_1t"] = CrocoddylDDP(lq_shooting_problem(problem), nthreads=1)
    return out


def _best_croc(stats: dict, crocs: dict) -> tuple[str, float]:
    """The faster Crocoddyl configuration (the conservative baseline for the ratios)."""
    name = min(crocs, key=lambda k: stats[k]["median_s"])
    return name, stats[name]["median_s"]


def _check_costs(ours: float, theirs: float, what: str) -> float:
    rel = abs(ours - theirs) / max(abs(theirs), 1e-300)
    if not rel <= COST_RTOL:
        raise AssertionError(f"{what}: rh-ddp cost {ours!r} and Crocoddyl's {theirs!r} differ by {rel:.2e} "
                             f"(relative), more than {COST_RTOL:g}.")
    return rel


# -- 1, 2: the double integrator -------------------------------------------------------------------------------

def double_integrator(repeats: int, before: str | None = None, clock: str = "wall") -> dict:
    """HS-DDP and the whole RH-DDP solve against Crocoddyl's nominal solve, and, with ``before`` (a checkout of an
    earlier version, :mod:`benchmarks.earlier_version`), that version's two solves interleaved with them; the
    earlier version must give the same worst costs and iteration counts (a faster solve of something else is no
    result). ``clock``: a name of :data:`benchmarks.timing.CLOCKS`. The solves in steady state (the default
    collection of :func:`benchmarks.timing.interleaved_medians`: the targets are judged on these), then this
    version's and Crocoddyl's again with every round starting cold after a full collection of the heap
    (``after_full_collection``: no target)."""
    from .crocoddyl_models import cost_offset
    from .earlier_version import EarlierVersion

    hs, rh = problems.double_integrator(robust=False), problems.double_integrator(robust=True)
    crocs = _crocs(hs)
    fns = {**{name: c.solve for name, c in crocs.items()}, "hs": lambda: solve(hs),
           "rh": lambda: solve(rh, options=LSE)}
    earlier = None if before is None else EarlierVersion(before, hs.horizon, hs.reset_steps[0], clock)
    try:
        if earlier is not None:
            fns.update(before_hs=earlier.solver("hs"), before_rh=earlier.solver("rh"))
        stats, outs = interleaved_medians(fns, repeats, clock=CLOCKS[clock])
    finally:
        if earlier is not None:
            earlier.close()
    r_hs, r_rh = outs["hs"], outs["rh"]
    best, t_c = _best_croc(stats, crocs)
    paired = {k: paired_ratio_median(stats, k, best) for k in ("hs", "rh")}
    croc = crocs[best]
    croc_cost = croc.cost + cost_offset(hs)
    rel = _check_costs(r_hs.worst_cost, croc_cost, "double integrator HS-DDP")
    out = {
        "clock": clock,
        "crocoddyl": {**stats[best], "cost": croc_cost, "iterations": croc.iterations, "config": best,
                      "all": {name: stats[name] for name in crocs}},
        "hs": {**stats["hs"], "cost": r_hs.worst_cost, "iterations": r_hs.iterations, "status": r_hs.status.value,
               "cost_rel_diff_vs_crocoddyl": rel, "ratio": stats["hs"]["median_s"] / t_c,
               "paired_ratio_median": paired["hs"], "target": HS_TARGET},
        "rh": {**stats["rh"], "worst_cost": r_rh.worst_cost, "iterations": r_rh.iterations,
               "status": r_rh.status.value, "ratio": stats["rh"]["median_s"] / t_c,
               "paired_ratio_median": paired["rh"], "target": RH_TARGET},
    }
    # the same solves with every round starting cold (benchmarks.timing's "full" collection), reported beside
    cold, _ = interleaved_medians({best: croc.solve, "hs": fns["hs"], "rh": fns["rh"]}, repeats,
                                  clock=CLOCKS[clock], collection="full")
    t_cold = cold[best]["median_s"]
    out["after_full_collection"] = {
        "crocoddyl": {k: v for k, v in cold[best].items() if k != "samples_s"},
        **{name: {"median_s": cold[name]["median_s"], "ratio": cold[name]["median_s"] / t_cold,
                  "paired_ratio_median": paired_ratio_median(cold, name, best)} for name in ("hs", "rh")}}
    if earlier is not None:
        out["before"] = {"checkout": earlier.checkout, "commit": earlier.commit}
        for name, now in (("hs", r_hs), ("rh", r_rh)):
            key = f"before_{name}"
            cost, iterations = outs[key]
            if (cost, iterations) != (now.worst_cost, now.iterations):
                raise AssertionError(f"double integrator {name}: the earlier version ({before}) gives worst cost "
                                     f"{cost!r} in {iterations} iterations, this one {now.worst_cost!r} in "
                                     f"{now.iterations}: the versions compute different numbers.")
            out["before"][name] = {**stats[key], "worst_cost": cost, "iterations": iterations,
                                   "ratio": stats[key]["median_s"] / t_c,
                                   "paired_ratio_median": paired_ratio_median(stats, key, best),
                                   "speedup": stats[key]["median_s"] / stats[name]["median_s"],
                                   "paired_speedup": paired_ratio_median(stats, key, name)}
    return out


# -- 4: scaling --------------------------------------------------------------------------------------------

def _repeats_for(n: int, base: int) -> int:
    return max(3, int(base * 1000 / max(n, 1000)))


def scaling_horizon(horizons, repeats: int) -> list[dict]:
    from .crocoddyl_models import cost_offset

    rows = []
    for n in horizons:
        hs, rh = problems.double_integrator(n, robust=False), problems.double_integrator(n, robust=True)
        crocs = _crocs(hs)
        stats, outs = interleaved_medians({**{name: c.solve for name, c in crocs.items()}, "hs": lambda: solve(hs),
                                           "rh": lambda: solve(rh, options=LSE)}, _repeats_for(n, repeats))
        best, t_c = _best_croc(stats, crocs)
        croc = crocs[best]
        _check_costs(outs["hs"].worst_cost, croc.cost + cost_offset(hs), f"double integrator n = {n}")
        rows.append({"n": n, "m": hs.reset_steps[0], "crocoddyl_config": best,
                     "crocoddyl_s": t_c, "hs_s": stats["hs"]["median_s"],
                     "rh_s": stats["rh"]["median_s"], "rh_iterations": outs["rh"].iterations,
                     "rh_per_iteration_s": stats["rh"]["median_s"] / max(outs["rh"].iterations, 1),
                     "hs_iterations": outs["hs"].iterations, "crocoddyl_iterations": croc.iterations,
                     "rh_status": outs["rh"].status.value})
    return rows


def scaling_vertices(nds, repeats: int, horizon: int = 1000) -> list[dict]:
    rows = []
    for nd in nds:
        problem = problems.box_problem(nd, horizon)
        D = problem.disturbance_set.vertices
        result = solve(problem, options=LSE)
        fast = LinearQuadraticRollout.for_problem(problem)
        policy = result.policy
        w = result.worst_vertex
        bp = DDPSolver(problem)
        bp.alpha, bp.mu = 1e4, 1e-9
        xs, us = result.xs, result.us
        stats, _ = interleaved_medians({
            "solve": lambda: solve(problem, options=LSE),
            "forward": lambda: fast(policy, D, result.kappas, 0.5),
            "backward": lambda: bp.backward_pass(xs, us, w),
        }, repeats)
        rows.append({"nd": nd, "v": len(D), "n": horizon, "nx": problem.nx, "nu": problem.nu,
                     "solve_s": stats["solve"]["median_s"], "iterations": result.iterations,
                     "solve_per_iteration_s": stats["solve"]["median_s"] / max(result.iterations, 1),
                     "forward_pass_s": stats["forward"]["median_s"], "backward_pass_s": stats["backward"]["median_s"],
                     "status": result.status.value})
    return rows


def _linear_fit_slope(x, y) -> float:
    """Slope of log y against log x (1 = linear)."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def plot(results: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    rows = results["scaling_horizon"]
    n = np.array([r["n"] for r in rows], float)
    for key, label, style in (("hs_s", "rh-ddp HS-DDP", "o-"), ("rh_s", "rh-ddp RH-DDP (complete solve)", "s-"),
                              ("rh_per_iteration_s", "rh-ddp RH-DDP per iteration", "d-"),
                              ("crocoddyl_s", "Crocoddyl SolverDDP (nominal)", "^--")):
        ax1.loglog(n, [1e3 * r[key] for r in rows], style, label=label)
    for r in rows:
        ax1.annotate(f"{r['rh_iterations']} it.", (r["n"], 1e3 * r["rh_s"]), textcoords="offset points",
                     xytext=(4, 4), fontsize=7)
    ref = 1e3 * rows[0]["hs_s"] * n / n[0]
    ax1.loglog(n, ref, ":", color="grey", label="∝ n")
    ax1.set_xlabel("horizon n (double integrator, m = 0.8 n)")
    ax1.set_ylabel("solve time (ms, median)")
    ax1.set_title("time against horizon")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=8)

    rows = results["scaling_vertices"]
    v = np.array([r["v"] for r in rows], float)
    ax2.loglog(v, [1e3 * r["solve_per_iteration_s"] for r in rows], "s-", label="RH-DDP solve / iteration")
    ax2.loglog(v, [1e3 * r["forward_pass_s"] for r in rows], "o-", label="one forward pass (all vertices)")
    ax2.loglog(v, [1e3 * r["backward_pass_s"] for r in rows], "^-", label="one backward pass")
    ref = 1e3 * rows[0]["forward_pass_s"] * v / v[0]
    ax2.loglog(v, ref, ":", color="grey", label="∝ v")
    ax2.set_xticks(v)
    ax2.set_xticklabels([str(int(x)) for x in v])
    ax2.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax2.set_xlabel(f"vertices v = 2^nd (box problem, nx = {rows[0]['nx']}, n = {rows[0]['n']})")
    ax2.set_ylabel("time (ms, median)")
    ax2.set_title("time against vertices")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _ms(s: float) -> str:
    return f"{1e3 * s:.3f}"


def _same_solves(section: dict, how, croc_s: float) -> list[str]:
    """The untargeted rows of the double integrator's HS-DDP and RH-DDP solves timed another way (``section``'s
    "hs" and "rh" records, ``how(record)`` saying which), against Crocoddyl's time ``croc_s``."""
    return [f"| the same {label}, {how(e)} | {_ms(e['median_s'])} | {_ms(croc_s)} | {e['ratio']:.2f} | "
            f"{e['paired_ratio_median']:.2f} | – | – |"
            for e, label in ((section["hs"], "HS-DDP"), (section["rh"], "RH-DDP, complete solve"))]


def table(results: dict) -> str:
    di = results["double_integrator"]
    lines = ["| benchmark | rh-ddp (ms) | Crocoddyl (ms) | ratio | paired ratio | target | met |",
             "|---|---:|---:|---:|---:|---:|:-:|"]
    c = di["crocoddyl"]["median_s"]
    h, r = di["hs"], di["rh"]
    clock = "" if di.get("clock", "wall") == "wall" else f", {di['clock']} time"
    lines.append(f"| double integrator HS-DDP (n = 1000, {h['iterations']} it.{clock}; Crocoddyl "
                 f"{di['crocoddyl']['iterations']} it., {di['crocoddyl']['config'].split('_')[1]}) | {_ms(h['median_s'])} | {_ms(c)} | "
                 f"{h['ratio']:.2f} | {h['paired_ratio_median']:.2f} | ≤ {h['target']:g} | "
                 f"{'yes' if h['ratio'] <= h['target'] else 'no'} |")
    lines.append(f"| double integrator RH-DDP, complete solve ({r['iterations']} it.) vs Crocoddyl nominal "
                 f"| {_ms(r['median_s'])} | {_ms(c)} | {r['ratio']:.2f} | "
                 f"{r['paired_ratio_median']:.2f} | ≤ {r['target']:g} | {'yes' if r['ratio'] <= r['target'] else 'no'} |")
    cold = di.get("after_full_collection")
    if cold:
        lines += _same_solves(cold, lambda e: "each round after a full collection of the heap (cold caches)",
                              cold["crocoddyl"]["median_s"])
    b = di.get("before")
    if b:
        lines += _same_solves(b, lambda e: (f"earlier version {b['commit'] or b['checkout']} (same numbers; this "
                                            f"version {e['speedup']:.2f}× faster, paired {e['paired_speedup']:.2f}×)"),
                              c)
    wk = results.get("walker", {})
    if wk.get("status") == "ok":
        h, q = wk["hs_ddp"], wk["rh_vs_hs"]
        node = "compiled" if wk["compiled_in_use"] else "Python"
        met_h, met_q = ("yes" if h["met"] else "no"), ("yes" if q["met"] else "no")
        lines.append(f"| walker HS-DDP, per iteration (n = {wk['n']}, {wk['fixed_iterations']} it. each; Crocoddyl's "
                     f"own contact and impulse models; rh-ddp node {node}) "
                     f"| {_ms(h['rh_ddp_per_iteration_s'])} | {_ms(h['crocoddyl_per_iteration_s'])} | "
                     f"{h['ratio']:.2f} | {h['paired_ratio']:.2f} | ≤ {h['target']:g} | {met_h} |")
        lines.append(f"| walker RH-DDP per iteration against HS-DDP's (v = {q['vertices']}, both converged; "
                     f"rh-ddp both) | {_ms(q['rh_per_iteration_s'])} | {_ms(q['hs_per_iteration_s'])} (HS) | "
                     f"{q['ratio']:.2f} | – | ≤ {q['target']:g} | {met_q} |")
    else:
        lines.append(f"| walker HS-DDP, per iteration | – | – | – | – | ≤ 2.0 | skipped: {wk.get('reason', 'not run')} |")
    out = [f"load average (1, 5, 15 min) before / after: {results['load_average_before']} / "
           f"{results.get('load_average_after')}; {results['versions']['cpu_count']} CPUs", "", "\n".join(lines),
           "ratio: of the medians; paired ratio: median over rounds of the two runs timed back to back", ""]
    rows = results.get("scaling_horizon")
    if rows:
        out.append("| n | rh-ddp HS (ms) | rh-ddp RH (ms) | RH iterations | RH per iteration (ms) | Crocoddyl (ms) "
                   "| HS ratio | RH ratio |")
        out.append("|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            out.append(f"| {r['n']} | {_ms(r['hs_s'])} | {_ms(r['rh_s'])} | {r['rh_iterations']} | "
                       f"{_ms(r['rh_per_iteration_s'])} | {_ms(r['crocoddyl_s'])} | {r['hs_s'] / r['crocoddyl_s']:.2f} | "
                       f"{r['rh_s'] / r['crocoddyl_s']:.2f} |")
        out.append(f"log-log slopes against n: HS {results['slopes']['hs_vs_n']:.2f}, RH "
                   f"{results['slopes']['rh_vs_n']:.2f}, RH per iteration "
                   f"{results['slopes']['rh_per_iteration_vs_n']:.2f}, Crocoddyl {results['slopes']['crocoddyl_vs_n']:.2f} "
                   "(1 = linear)")
        out.append("")
    rows = results.get("scaling_vertices")
    if rows:
        out.append("| v | RH solve (ms) | iterations | per iteration (ms) | forward pass (ms) | backward pass (ms) |")
        out.append("|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            out.append(f"| {r['v']} | {_ms(r['solve_s'])} | {r['iterations']} | {_ms(r['solve_per_iteration_s'])} | "
                       f"{_ms(r['forward_pass_s'])} | {_ms(r['backward_pass_s'])} |")
        out.append(f"log-log slopes against v: forward pass {results['slopes']['forward_vs_v']:.2f}, per iteration "
                   f"{results['slopes']['per_iteration_vs_v']:.2f} (1 = linear)")
        out.append("")
    ct = results.get("compile_time")
    if ct:
        out.append("| first call in a fresh process | import rh_ddp (s) | first HS solve (s) | one-time HS (s) | "
                   "one-time RH extra (s) |")
        out.append("|---|---:|---:|---:|---:|")
        for key, label in (("cold", "empty numba cache (compiles)"), ("warm", "warm numba cache (loads)")):
            d = ct[key]
            out.append(f"| {label} | {d['import_s']:.3f} | {d['hs_first_s']:.3f} | {d['hs_one_time_s']:.3f} | "
                       f"{d['rh_one_time_s']:.3f} |")
        out.append("")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(REPO, "benchmarks", "results.json"), help="JSON output path")
    ap.add_argument("--plot", default=os.path.join(REPO, "docs", "benchmark_scaling.png"), help="scaling plot PNG")
    ap.add_argument("--repeats", type=int, default=31, help="timed runs per measurement (medians)")
    ap.add_argument("--quick", action="store_true", help="few repeats, short scaling sweeps (a smoke test)")
    ap.add_argument("--skip-walker", action="store_true")
    ap.add_argument("--skip-compile", action="store_true", help="skip the fresh-process compile-time runs")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                    help="the double-integrator rows' clock: wall, or the process's CPU time (fairer on a shared "
                         "machine: it leaves out the time other processes hold the cores)")
    ap.add_argument("--before", metavar="DIR", help="a checkout of an earlier version (git worktree add DIR COMMIT): "
                    "its double-integrator solves timed interleaved with this version's")
    args = ap.parse_args(argv)
    if args.before is not None and not os.path.isdir(os.path.join(args.before, "rh_ddp")):
        ap.error(f"--before {args.before!r} is not a checkout of rh-ddp (no rh_ddp folder in it)")

    repeats = 3 if args.quick else args.repeats
    horizons = [250, 1000] if args.quick else [250, 1000, 4000, 16000]
    nds = [1, 2, 3] if args.quick else [1, 2, 3, 4, 5]
    t0 = time.perf_counter()
    results = {"versions": _versions(), "repeats": repeats, "backend": "numba"}  # the kernels' one implementation
    # Warm up (compile or load every kernel this run uses) before any timing.
    solve(problems.double_integrator(robust=True), options=LSE)
    results["load_average_before"] = [round(x, 2) for x in os.getloadavg()]
    results["double_integrator"] = double_integrator(repeats if args.quick else max(repeats, 101), args.before,
                                                    args.clock)
    print("double integrator done", file=sys.stderr)

    if args.skip_walker:
        results["walker"] = {"status": "skipped", "reason": "--skip-walker"}
    else:
        try:
            from .crocoddyl_walker import crocoddyl_walker_benchmark
            results["walker"] = {"status": "ok", **crocoddyl_walker_benchmark(max(3, repeats // 6))}
        except Exception as exc:  # the walker model or Crocoddyl is missing: say so, go on
            results["walker"] = {"status": "skipped", "reason": f"{type(exc).__name__}: {exc}"}
        print("walker done", file=sys.stderr)

    results["scaling_horizon"] = scaling_horizon(horizons, max(3, repeats // 2))
    for nd in nds:
        solve(problems.box_problem(nd, 50), options=LSE)  # compile the box problem's sizes before timing
    results["scaling_vertices"] = scaling_vertices(nds, max(3, repeats // 3))
    sh, sv = results["scaling_horizon"], results["scaling_vertices"]
    results["slopes"] = {
        "hs_vs_n": _linear_fit_slope([r["n"] for r in sh], [r["hs_s"] for r in sh]),
        "rh_vs_n": _linear_fit_slope([r["n"] for r in sh], [r["rh_s"] for r in sh]),
        "rh_per_iteration_vs_n": _linear_fit_slope([r["n"] for r in sh], [r["rh_per_iteration_s"] for r in sh]),
        "crocoddyl_vs_n": _linear_fit_slope([r["n"] for r in sh], [r["crocoddyl_s"] for r in sh]),
        "forward_vs_v": _linear_fit_slope([r["v"] for r in sv], [r["forward_pass_s"] for r in sv]),
        "per_iteration_vs_v": _linear_fit_slope([r["v"] for r in sv], [r["solve_per_iteration_s"] for r in sv]),
    }
    print("scaling done", file=sys.stderr)
    if not args.skip_compile:
        from .compile_time import measure
        results["compile_time"] = measure(REPO, warm_runs=1 if args.quick else 3)
    results["wall_time_s"] = time.perf_counter() - t0
    results["load_average_after"] = [round(x, 2) for x in os.getloadavg()]

    plot(results, args.plot)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(results, fh, indent=2, default=lambda o: o.item() if hasattr(o, "item") else str(o))
    print(table(results))
    print(f"JSON: {args.out}\nplot: {args.plot}")
    return 0
