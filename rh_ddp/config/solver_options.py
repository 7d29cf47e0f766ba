"""The solver options a config sets that the solver chosen for its problem does not read: said once, naming the
file, and left out of the options the solves get (so that the solves do not say it again).

A config's ``[solver]`` and ``[solver.rh]`` hold the options of both solvers (:mod:`rh_ddp.solvers.options`); only
the problem, built from the schedule, says which solver plans RH-DDP (several uncertain resets: the epigraph always;
one: ``robust_model``). HS-DDP plans D = {0}, where no option of either changes anything. The options kept are
checked against the problem as the solve will check them (:func:`rh_ddp.solver.uses_epigraph`), before any solve:
a combination the chosen solver refuses is a config error, not a failure after HS-DDP's solve.
"""

from __future__ import annotations

import dataclasses
import warnings

from ..errors import OptionError
from ..problem import HybridProblem
from ..solvers.entry import uses_epigraph
from ..solvers.options import IgnoredOptionWarning, SolverOptions, ignored_options, ignored_sentence
from .values import ConfigError

__all__ = ["read_options", "setting_tables"]


def setting_tables(doc: dict | None, names: list[str]) -> str:
    """The config tables that set any of ``names``: "[solver]", "[solver.rh]" or both ("[solver] or [solver.rh]"
    when ``doc`` is not known)."""
    solver = (doc or {}).get("solver", {})
    solver = solver if isinstance(solver, dict) else {}
    rh = solver.get("rh", {})
    found = [table for table, keys in (("[solver]", solver), ("[solver.rh]", rh if isinstance(rh, dict) else {}))
             if any(name in keys for name in names)]
    return " and ".join(found) if found else "[solver] or [solver.rh]"


def read_options(options: SolverOptions, problem: HybridProblem, source: str, doc: dict | None = None) -> SolverOptions:
    """``options`` with the ones RH-DDP's solver does not read for ``problem`` back at their defaults, each named
    in one warning with the config file and the tables of ``doc`` (the parsed config) that set them
    (:class:`~rh_ddp.solvers.options.IgnoredOptionWarning`)."""
    resets = len(problem.uncertain_resets)
    ignored = ignored_options(options, resets)
    if ignored:
        warnings.warn(f"{source}: {setting_tables(doc, ignored)} {ignored_sentence(ignored, resets)}.",
                      IgnoredOptionWarning, stacklevel=3)
        default = SolverOptions()
        kept = {name: getattr(default, name) for name in ignored}  # (robust_model's default is the epigraph)
        options = dataclasses.replace(options, **kept)
    try:
        uses_epigraph(problem, options)  # the solve's own refusals of its options for this problem
    except OptionError as exc:
        raise ConfigError(f"{source}: {setting_tables(doc, ['robust_model'])} {str(exc).rstrip('.')}.") from None
    return options
