"""The impact resets on the compiled node (:class:`rh_ddp.compiled.ImpactNode`) against their Python path, in one
run: ``python -m benchmarks.compiled_impact [--steps 2,4:active] [--repeats R] [--json FILE]``.

- Per call, two resets (:class:`rh_ddp.legged.ImpactReset`: the impact, an optional relabelling, the disturbance
  and the "keep" projection): the two-link walker's heel strike (planar contacts: the impact and the projection
  compiled) and a Solo12 touchdown on four feet with its base's velocity disturbed (3-D contacts: the projection
  compiled, the impact Pinocchio's own ``impulseDynamics``), ``apply`` and ``jacobians``, compiled and on the
  Python path, the fastest of repeated batches, and the largest difference between the two paths' outputs.
- End to end, ``rh-ddp demo walker --scenario steps``'s two solves (HS-DDP from the step-by-step warm start, then
  RH-DDP's scenario tree: :func:`rh_ddp.demos.walker_demo.solve_walker`) for each K, with and without the compiled
  impact, interleaved (:func:`benchmarks.timing.interleaved_medians`), with both paths' iterations and worst
  costs, which must agree (the runner stops otherwise).
"""

from __future__ import annotations

import argparse
from unittest import mock

import numpy as np

from rh_ddp import compiled

from .contact_nodes import _per_call_us
from .report import report
from .timing import interleaved_medians, paired_ratio_median

#: How far the two paths' worst costs may differ in an end-to-end solve (they agree to rounding per call).
COST_TOLERANCE = 1e-8


def _python_path():
    """A context in which the impacts built inside it take the Python path."""
    return mock.patch.object(compiled, "impact_node", lambda *args: None)


def _resets():
    """(name, a factory of the reset, its pre-impact configuration)."""
    from rh_ddp.legged import ImpactReset, VelocityDisturbance, load_robot
    from rh_ddp.robots import two_link_walker as walker

    solo = load_robot("solo12")
    feet = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]
    return [("two-link walker heel strike", walker.impact_reset, np.array([0.1, 0.95, 0.25, 0.5])),
            ("Solo12 touchdown, 4 feet", lambda: ImpactReset(solo.model, feet, VelocityDisturbance(
                coordinates=[0, 2], kinds="scale", nominal=1.0)), solo.reference("standing"))]


def per_call(batch: int = 200, repeats: int = 15) -> dict:
    """Each reset's apply and jacobians per call, compiled and Python, at an off-nominal pre-impact state."""
    import pinocchio as pin

    out = {"status": compiled.status(), "resets": {}}
    for name, make, q0 in _resets():
        with _python_path():
            python = make()
        reset = make()
        model = reset.model
        rng = np.random.default_rng(1)
        q = pin.integrate(model, q0, 0.1 * rng.standard_normal(model.nv))
        x, d = np.concatenate([q, rng.standard_normal(model.nv)]), 0.1 * rng.uniform(-1, 1, reset.nd)
        r = {"compiled_in_use": reset._project.node is not None}
        for path, obj in (("compiled", reset), ("python", python)):
            r[f"{path}_apply_us"] = _per_call_us(lambda: obj.apply(x, d), batch, repeats)
            r[f"{path}_jacobians_us"] = _per_call_us(lambda: obj.jacobians(x, d), batch, repeats)
        a, b = (reset.apply(x, d), *reset.jacobians(x, d)), (python.apply(x, d), *python.jacobians(x, d))
        r["max_difference"] = float(max(np.abs(p - s).max() for p, s in zip(a, b)))
        out["resets"][name] = r
    return out


def end_to_end(steps: int, repeats: int, scenarios: str = "all") -> dict:
    """The steps demo's two solves for K = ``steps`` (RH-DDP's tree: ``scenarios``, "all" or "active"), compiled
    impulse against the Python path, interleaved."""
    from rh_ddp.demos import walker_demo

    def solve(python: bool):
        def run():
            if python:
                with _python_path():
                    return walker_demo.solve_walker("steps", steps=steps, scenarios=scenarios)[1]
            return walker_demo.solve_walker("steps", steps=steps, scenarios=scenarios)[1]
        return run

    stats, outs = interleaved_medians({"compiled": solve(False), "python": solve(True)}, repeats)
    rows = {}
    for name, results in outs.items():
        rows[name] = {method: {"iterations": int(r.iterations), "worst_cost": float(r.worst_cost)}
                      for method, r in results.items()}
    for method in rows["compiled"]:
        c, p = rows["compiled"][method], rows["python"][method]
        if c["iterations"] != p["iterations"] or abs(c["worst_cost"] - p["worst_cost"]) > COST_TOLERANCE:
            raise SystemExit(f"K = {steps}: the two paths' {method} solves differ ({c} against {p}).")
    return {"steps": steps, "scenarios": scenarios, "compiled_s": stats["compiled"]["median_s"], "python_s": stats["python"]["median_s"],
            "speedup": stats["python"]["median_s"] / stats["compiled"]["median_s"],
            "paired_speedup": paired_ratio_median(stats, "python", "compiled"), "repeats": repeats,
            "solves": rows["compiled"]}


def format_table(results: dict) -> str:
    c = results["per_call"]
    lines = [c["status"], f"{'per call':40s} {'':9s} {'apply':>9s} {'jacobians':>10s}"]
    for name, r in c["resets"].items():
        lines += [f"{name:40s} {'python':9s} {r['python_apply_us']:7.1f}µs {r['python_jacobians_us']:8.1f}µs",
                  f"{'':40s} {'compiled':9s} {r['compiled_apply_us']:7.1f}µs {r['compiled_jacobians_us']:8.1f}µs"
                  + ("" if r["compiled_in_use"] else "  (not in use: both rows time the Python path)"),
                  f"{'':40s} {'speedup':9s} {r['python_apply_us'] / r['compiled_apply_us']:8.2f}x "
                  f"{r['python_jacobians_us'] / r['compiled_jacobians_us']:9.2f}x   (max |compiled - python| "
                  f"{r['max_difference']:.1e})"]
    lines += ["", f"{'steps demo solves (HS-DDP + RH-DDP)':40s} {'python':>9s} {'compiled':>9s} {'speedup':>8s} "
                  f"{'paired':>7s}  iterations HS / RH, worst RH"]
    for r in results["end_to_end"]:
        hs, rh = r["solves"].get("hs-ddp", {}), r["solves"].get("rh-ddp", {})
        lines.append(f"{'K = %d, %s leaves (median of %d)' % (r['steps'], r['scenarios'], r['repeats']):40s} "
                     f"{r['python_s']:8.2f}s {r['compiled_s']:8.2f}s {r['speedup']:7.2f}x {r['paired_speedup']:6.2f}x  "
                     f"{hs.get('iterations', '-')} / {rh.get('iterations', '-')}, {rh.get('worst_cost', float('nan')):.4f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.compiled_impact", description=__doc__.splitlines()[0])
    ap.add_argument("--steps", default="2,4:active",
                    help="the end-to-end rows, comma-separated: K, or K:active for RH-DDP's reduced tree (default "
                         "2,4:active)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved rounds of each end-to-end row (default 3)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    rows = [item.strip().partition(":") for item in args.steps.split(",") if item.strip()]
    results = {"per_call": per_call(),
               "end_to_end": [end_to_end(int(k), args.repeats, tree or "all") for k, _, tree in rows]}
    return report(format_table(results), results, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
