"""Two refusals a config gets before anything is built or rolled out, each naming its keys: a plan whose solves or
grid evaluation need more memory than the machine has available (:func:`check_fits`, :mod:`rh_ddp.resources`), and
costs that are not finite where the first rollout starts (:func:`check_costs_at_x0`)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import resources
from ..problem import HybridProblem
from .values import ConfigError, Table, int_text, keys_text

__all__ = ["check_costs_at_x0", "check_fits"]


def check_fits(source: str, size: resources.PlanSize, timing: Table, doc: dict, implied: frozenset,
                dt_adjustable: bool, several: bool = False) -> None:
    """Refuse, naming the key, a config whose solves or grid evaluation need more memory than the machine has
    available (:mod:`rh_ddp.resources`); called before the problem is built or anything rolled out."""
    available = resources.available_bytes()
    if available is None:
        return
    have = f"more than the {resources.format_bytes(available)} this machine has available"
    need = resources.plan_bytes(size)
    if need > available:
        if size.vertices > 1 and resources.plan_bytes(dataclasses.replace(size, vertices=1)) <= available:
            what = (f"the impacts' disturbances have nd = {size.nd} components together, so the scenario tree has "
                    f"2^{size.nd} = {resources.format_count(size.vertices)} leaves" if several else
                    f"[disturbance] has nd = {size.nd} components, so D has 2^{size.nd} = "
                    f"{resources.format_count(size.vertices)} vertices")
            raise ConfigError(
                f"{source}: {what}, each rolled out at every line-search trial, and the RH-DDP solve needs about "
                f"{resources.format_bytes(need)}, {have}; disturb fewer velocity coordinates.")
        default = " (the default)" if ("timing", "horizon") in implied or not timing.has("horizon") else ""
        raise ConfigError(
            f"{source}: [timing] horizon = {int_text(size.horizon)}{default} needs about "
            f"{resources.format_bytes(need)} for the solves, {have}; use a shorter horizon"
            f"{' or a larger dt' if dt_adjustable else ''}.")
    need = resources.evaluation_bytes(size)
    if need > available:
        given = isinstance(doc.get("evaluation"), dict) and "grid" in doc["evaluation"]
        raise ConfigError(
            f"{source}: [evaluation] grid = {int_text(size.grid)}{'' if given else ' (the default)'} means "
            f"{int_text(size.grid)}^{size.nd} = {resources.format_count(size.grid_rollouts)} closed-loop rollouts "
            f"of n = {int_text(size.horizon)} steps, which need about {resources.format_bytes(need)}, {have}; use a "
            f"smaller grid or a shorter horizon.")


def check_costs_at_x0(problem: HybridProblem, source: str, x0_keys: list, costs: Table) -> None:
    """The costs the first rollout starts with must be finite: the running cost's state terms at x0 (with u = u_ref),
    the running cost at x0 with zero controls (the warm starts' first control), the terminal cost at x0; a
    non-finite one is refused naming the keys it is computed from."""
    references = [(costs, k) for k in ("reference_configuration", "reference_velocity", "reference_base_xy")]
    state = [(costs, "state_weights"), (costs, "frame_targets")] + references
    control = [(costs, "control_weights"), (costs, "control_reference")]
    terminal = [(costs, "terminal_weights"), (costs, "terminal_frame_targets")] + references
    rc = next(node for node in problem.nodes if node.has_control).cost
    tc, x0 = problem.terminal_cost, problem.x0
    u_ref = getattr(rc, "u_ref", np.zeros(problem.nu))
    with np.errstate(all="ignore"):
        values = (("the running cost at x0 and u = u_ref", float(rc.value(x0, u_ref)), state),
                  ("the running cost at x0 and u = 0", float(rc.value(x0, np.zeros(problem.nu))), control),
                  ("the terminal cost at x0", float(tc.value(x0)), terminal))
    for what, value, keys in values:
        if not math.isfinite(value):
            named = keys_text(keys + x0_keys)
            raise ConfigError(f"{source}: {what} is {value}, not a finite number: check "
                              f"{named or 'the weights and x0'}.")
