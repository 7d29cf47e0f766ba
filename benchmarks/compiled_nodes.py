"""Per node, ContactDynamics on the compiled node (rh_ddp.compiled) against its Python path, in one run:
``python -m benchmarks.compiled_nodes``; beside Crocoddyl's compiled contact models too where crocoddyl imports
(the ``bench`` extra, whose pin 4.0.0 needs the node built against it: ``pip install --no-build-isolation -e .``
in that environment, with setuptools, wheel and cmeel-eigen installed; else the node is not in use there and only
the Python path is timed).

The cases are :mod:`benchmarks.crocoddyl_nodes`'s: the two-link walker's stance node (planar contact, the compiled
rows node; its foot on the anchor, where Crocoddyl's ContactModel2D computes the same model), Solo12 on four point
feet and TALOS's legs on two soles in LOCAL (Pinocchio's constraint-dynamics path; states off the plan, feet off
their anchors). Each mode is timed as
it is (compiled where in use) and with its node removed (the Python path, the same numbers), as the fastest of
repeated batches (``contact_nodes._per_call_us``): ``step`` alone and ``step`` + ``jacobians``.
"""

from __future__ import annotations

import argparse

import numpy as np

from .contact_nodes import _per_call_us
from .crocoddyl_nodes import TARGET, _cases, _crocoddyl_node
from .report import report


def _times(mode, x, u, batch, repeats) -> tuple[float, float]:
    step = _per_call_us(lambda: mode.step(x, u), batch, repeats)
    both = _per_call_us(lambda: (mode.step(x, u), mode.jacobians(x, u)), batch, repeats)
    return step, both


def compiled_node_benchmark(batch: int = 200, repeats: int = 15, crocoddyl: bool = True) -> dict:
    from rh_ddp import compiled

    out = {"status": compiled.status(), "cases": {}}
    for name, mode, x, u, spec, _ in _cases():
        if mode._rows is not None and mode._rows.adaptive:  # rows chosen per call (Solo8): no compiled node
            continue
        r = {}
        node = mode._node
        if node is not None:
            r["compiled_step_us"], r["compiled_step_jacobians_us"] = _times(mode, x, u, batch, repeats)
            (fx, fu), y = mode.jacobians(x, u), mode.step(x, u)
        mode._node = None  # the Python path of the same mode
        r["python_step_us"], r["python_step_jacobians_us"] = _times(mode, x, u, batch, repeats)
        if node is not None:
            Fx, Fu = mode.jacobians(x, u)
            r["max_difference"] = float(max(np.abs(y - mode.step(x, u)).max(), np.abs(fx - Fx).max(),
                                            np.abs(fu - Fu).max()))
            r["step_speedup"] = r["python_step_us"] / r["compiled_step_us"]
            r["step_jacobians_speedup"] = r["python_step_jacobians_us"] / r["compiled_step_jacobians_us"]
        mode._node = node
        if crocoddyl:
            try:
                import crocoddyl as _  # noqa: F401
            except ImportError:
                crocoddyl = False
        if crocoddyl:
            iam, data, nu = _crocoddyl_node(nu_rh=mode.nu, **spec)
            u_c = np.zeros(nu)
            u_c[nu - mode.nu:] = u
            r["crocoddyl_calc_us"] = _per_call_us(lambda: iam.calc(data, x, u_c), batch, repeats)
            r["crocoddyl_calc_calcdiff_us"] = _per_call_us(
                lambda: (iam.calc(data, x, u_c), iam.calcDiff(data, x, u_c)), batch, repeats)
        out["cases"][name] = r
    return out


def format_table(results: dict) -> str:
    lines = [results["status"]]
    head = f"{'robot, contacts':42s} {'':8s} {'step':>9s} {'+jacobians':>11s}"
    lines += [head, "-" * len(head)]
    for name, r in results["cases"].items():
        rows = [("python", r["python_step_us"], r["python_step_jacobians_us"])]
        if "compiled_step_us" in r:
            rows.append(("compiled", r["compiled_step_us"], r["compiled_step_jacobians_us"]))
        if "crocoddyl_calc_us" in r:
            rows.append(("crocoddyl", r["crocoddyl_calc_us"], r["crocoddyl_calc_calcdiff_us"]))
        for i, (what, step, both) in enumerate(rows):
            lines.append(f"{name if i == 0 else '':42s} {what:8s} {step:7.1f}µs {both:9.1f}µs")
        if "compiled_step_us" in r:
            lines.append(f"{'':42s} {'speedup':8s} {r['step_speedup']:8.2f}x {r['step_jacobians_speedup']:10.2f}x"
                         f"   (max |compiled - python| {r['max_difference']:.1e})")
        if "crocoddyl_calc_us" in r:
            best = "compiled_step_us" if "compiled_step_us" in r else "python_step_us"
            best_both = best.replace("step_us", "step_jacobians_us")
            s, b = r[best] / r["crocoddyl_calc_us"], r[best_both] / r["crocoddyl_calc_calcdiff_us"]
            met = "yes" if max(s, b) <= TARGET else "no"
            lines.append(f"{'':42s} {'/ croc':8s} {s:8.2f}x {b:10.2f}x   (rh-ddp's {best.split('_')[0]} path; "
                         f"target <= {TARGET:g}: {met})")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--no-crocoddyl", action="store_true", help="do not time Crocoddyl even if it imports")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    results = compiled_node_benchmark(args.batch, args.repeats, crocoddyl=not args.no_crocoddyl)
    return report(format_table(results), results, args.json)


if __name__ == "__main__":
    raise SystemExit(main())
