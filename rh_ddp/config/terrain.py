"""A config's ground of uncertain height (``[contacts] ground_offset`` and ``[terrain]``): the combinations the
events layer plans, checked when the config is built, and the settings :mod:`rh_ddp.events.plan` plans with.

With ``ground_offset`` the config's one impact is a touchdown triggered by contact on a ground anywhere in
``ground_height`` + [lower, upper] (docs/design-terrain.md), planned by the comb-tree minimax of
:mod:`rh_ddp.solvers.event_tree` on the landing :func:`rh_ddp.events.legged_landing.landing_from_config` builds.
That layer plans one touchdown, from free flight (a landing) or with ``[contacts] before`` held on the ground until
it (a step, e.g. a trot's), on a robot by name, with the config's quadratic costs and torque bound; everything else
a config can say that it would silently drop is refused here, one sentence naming the key: a schedule of
``[[impacts]]``, a robot from a URDF file, a post-impact velocity
disturbance beside the ground's, an uncertain initial state, frame targets, the pre-impact cost, the log-sum-exp
robust model, the adaptive policy, and the fixed-step plan's own keys (``[evaluation] grid``, ``refine_rounds``,
``[solver] rh_warm_start``, ``feedback``, ``nominal_tie_break``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .sections import ContactsSection, CostsSection, InitialStateSection, SolverSection, TerrainSection
from .values import ConfigError


@dataclass(frozen=True)
class TerrainSettings:
    """The ground's interval (m, about ``ground_height``) and the planning options of ``[terrain]``."""

    ground_offset: tuple[float, float]
    planned_grounds: int
    evaluated_grounds: int
    extra_flight_steps: int
    level_feet_weight: float | None

    def planned_offsets(self) -> np.ndarray:
        return np.linspace(*self.ground_offset, self.planned_grounds)

    def evaluated_offsets(self) -> np.ndarray:
        return np.linspace(*self.ground_offset, self.evaluated_grounds)


def read_terrain(doc: dict, source: str) -> TerrainSettings | None:
    """The settings of a parsed config document (None without ``[contacts] ground_offset``), every combination the
    events layer does not plan refused with a :class:`ConfigError` naming the key."""
    contacts, _ = ContactsSection.read(doc, source)
    terrain, table = TerrainSection.read(doc, source)
    offset = contacts.ground_offset
    if offset is None:
        given = [k for k in TerrainSection.keys() if table.has(k)]
        if given or "terrain" in doc:
            what = f"[terrain] {given[0]}" if given else "[terrain]"
            _fail(source, f"{what} applies only with [contacts] ground_offset (a ground of uncertain height)")
        return None
    _check_supported(doc, source)
    return TerrainSettings(offset, terrain.planned_grounds, terrain.evaluated_grounds, terrain.extra_flight_steps,
                           terrain.level_feet_weight)


def terrain_of(config) -> TerrainSettings | None:
    """The settings of a built :class:`~rh_ddp.config.PlanConfig` (from its stored text), or None."""
    import tomllib

    return read_terrain(tomllib.loads(config.text), config.source)


def _fail(source: str, message: str):
    raise ConfigError(f"{source}: {message}.")


def _check_supported(doc: dict, source: str) -> None:
    """Refuse what the events layer's landing would drop (module docstring)."""
    where = "[contacts] ground_offset"
    if "impacts" in doc:
        _fail(source, f"{where} plans one touchdown from free flight (the events layer); a schedule of [[impacts]] "
                      f"is not supported with it")
    if "name" not in doc.get("robot", {}):
        _fail(source, f"{where} needs [robot] name (an example-robot-data robot, rebuilt on the events layer's "
                      f"Euclidean base chart); a robot from [robot] urdf is not supported with it")
    dist = doc.get("disturbance", {})
    if isinstance(dist, dict) and any(np.any(np.asarray(dist.get(k, [0.0]), dtype=float) != 0.0)
                                      for k in ("lower", "upper")):
        _fail(source, f"{where} is planned alone: the events layer takes no post-impact velocity disturbance beside "
                      f"the ground's, so [disturbance] lower and upper must be zeros")
    init, _ = InitialStateSection.read(doc, source)
    if init.uncertainty is not None:
        _fail(source, f"{where} is planned from a known x0: [initial_state] uncertainty is not supported with it")
    costs, _ = CostsSection.read(doc, source)
    if costs.frame_targets or costs.terminal_frame_targets:
        _fail(source, f"{where}: [costs] frame_targets and terminal_frame_targets are not carried by the events "
                      f"layer's landing")
    if costs.pre_impact_weight != 0.0:
        _fail(source, f"{where}: [costs] pre_impact_weight is not carried by the events layer's landing (its "
                      f"touchdown cost is the level-feet penalty, [terrain] level_feet_weight)")
    for section, keys in (("evaluation", ("grid", "refine_rounds")),
                          ("solver", ("rh_warm_start", "feedback", "nominal_tie_break")),
                          ("contacts", ("level_soles",))):
        given = [k for k in keys if k in doc.get(section, {})]
        if given:
            _fail(source, f"{where}: [{section}] {given[0]} is the fixed-step plan's and is not used by the events "
                          f"layer (the grounds evaluated are [terrain] evaluated_grounds); leave it out")
    solver, _ = SolverSection.read(doc, source)
    if solver.rh.robust_model != "epigraph":
        _fail(source, f"{where} is planned by the comb-tree minimax (an epigraph SQP): [solver.rh] robust_model = "
                      f"{solver.rh.robust_model!r} is not supported with it")
    if solver.rh.policy == "adaptive":
        _fail(source, f"{where} plans its own branched policy (one stance law per planned ground): [solver.rh] "
                      f"policy = {solver.rh.policy!r} is not supported with it")
