"""The solver's options, :class:`SolverOptions`: one frozen type for both solvers, whose algorithm choice is explicit
(``robust_model``) and validated here, with every other combination the solvers cannot honour.

``robust_model`` chooses how a solve takes the worst case over one uncertain reset's vertices: ``"epigraph"`` (the
default, everywhere: the API, ``[solver]`` in a config and the demos), the minimax SQP of
:mod:`rh_ddp.solvers.epigraph`, which holds the max exactly; or ``"lse"``, the paper's log-sum-exp RH-DDP
(:mod:`rh_ddp.solvers.lse`), which the paper reproductions name explicitly. Several uncertain resets always take the
epigraph (the scenario tree), and a problem without one (HS-DDP, D = {0}; classical DDP) always takes the DDP of
:mod:`rh_ddp.solvers.lse`: :func:`solver_for` says which, and refuses options the chosen solver ignores.

Retired options are translated in one place, :meth:`SolverOptions.from_mapping` (what a config's ``[solver]``
goes through), with a deprecation warning naming the key: ``backend`` (it had one legal value, the numba kernels)
and ``robust_model = "auto"`` (it meant the epigraph, now the default).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields

from ..errors import OptionError
from ..lse import BETA_RULES

__all__ = ["IgnoredOptionWarning", "LSE_OPTIONS", "POLICIES", "REDUCED_NO_ADAPTIVE", "REDUCED_NO_NOMINAL_WEIGHT",
           "ROBUST_MODELS", "SCENARIOS", "SolverOptions", "ignored_options", "solver_for"]

#: ``robust_model``: the default first.
ROBUST_MODELS = ("epigraph", "lse")
#: ``policy``: the default first.
POLICIES = ("auto", "trajectory", "adaptive")
#: ``scenarios``: the default first.
SCENARIOS = ("all", "active")
#: Why ``scenarios`` "active" (a reduced tree, rh_ddp.solvers.active_leaves) refuses a nominal weight, and the adaptive policy.
REDUCED_NO_NOMINAL_WEIGHT = ('scenarios "active" (a reduced scenario tree) takes no nominal_weight: its leaves are '
                             'combinations of the resets\' vertices, and d = 0 is none; set nominal_weight to 0 or '
                             'scenarios to "all".')
REDUCED_NO_ADAPTIVE = ('scenarios "active" (a reduced scenario tree) returns one trajectory with gains: the policy '
                       'that adapts to the impact blends every combination of vertices; use policy "trajectory" or '
                       '"auto", or scenarios "all".')

#: The options only the log-sum-exp RH-DDP reads: its α annealing and its β (the epigraph holds the max exactly and
#: has neither).
LSE_OPTIONS = ("alpha0", "alpha_growth", "alpha_max", "beta_rule", "adaptive_beta")


class IgnoredOptionWarning(UserWarning):
    """An option was set that the solver chosen for the problem does not read."""


@dataclass(frozen=True)
class SolverOptions:
    """Every knob of the solvers, with the paper's constants as defaults where it gives them, and one default per
    option (the module docstring)."""

    beta_rule: str = "tight"        # "tight" (exact over-approximation condition) or "paper" (eq. 24)
    alpha0: float = 1.0             # initial LSE tightness α
    alpha_growth: float = 10.0      # annealing factor (§4.3)
    alpha_max: float = 1e4          # last α; log(v)/α_max is the surrogate's remaining gap
    max_iter: int = 200
    tol: float = 1e-9               # relative tolerance on expected and accepted reductions
    armijo_b: float = 0.5           # b of eq. (10)/(25)
    backtrack_c: float = 0.5        # c: ε <- c ε
    min_step: float = 2.0 ** -12    # smallest ε tried
    reg_init: float = 1e-9          # μ, Levenberg–Marquardt on Q_uu
    reg_min: float = 1e-9
    reg_max: float = 1e9
    reg_factor: float = 10.0
    # (lse) Scale β by η ∈ (0, 1], adapted like a trust region: η shrinks tenfold after a full step that did better
    # than the model predicted (the over-approximation was needlessly conservative) and grows back tenfold after a
    # shortened or rejected step. η = 1 always (False) is the paper's Theorem-1-safe model, which can crawl when the
    # softmax saturates far from the balance of the vertices (β ~ |ΔB|²/gap); the line search on the true worst case
    # keeps every accepted iterate a decrease either way.
    adaptive_beta: bool = False
    # How a solve takes the worst case over one uncertain reset's vertices: "epigraph", the minimax SQP of
    # rh_ddp.solvers.epigraph, which holds the max exactly by a QP over the vertices' weights, each vertex's value
    # expanded along its own rollout (no α, no β; control bounds by Box-DDP in its sweep); "lse", the paper's
    # log-sum-exp surrogate with α annealing and β (rh_ddp.solvers.lse). Several uncertain resets always take the
    # epigraph (the scenario tree).
    robust_model: str = ROBUST_MODELS[0]
    # (epigraph) w in [0, 1): the epigraph minimises (1 − w)·(the worst case) + w·(the nominal cost, d = 0), so a
    # robust plan can be asked to give up some worst case for a smaller nominal cost (0: the worst case alone).
    nominal_weight: float = 0.0
    # (epigraph) The policy a robust solve returns: "auto", the adaptive one only where one trajectory does more
    # than adaptive_policy.AUTO_MARGIN worse on the vertices and points inside D; "trajectory", the paper's one
    # trajectory with feedback gains (the scenario tree compressed); "adaptive", one post-impact law per vertex
    # blended by the post-impact state the robot measures (rh_ddp.adaptive_policy.ImpactAdaptivePolicy). The
    # log-sum-exp returns one trajectory: "auto" is that there, "adaptive" is refused.
    policy: str = POLICIES[0]
    # (epigraph) Which leaves of the scenario tree a robust solve differentiates: "all", every combination of the
    # uncertain resets' vertices (the exact tree); "active", constraint generation (rh_ddp.solvers.active_leaves):
    # reduced trees over the leaves that decide the worst case, grown until no other leaf's closed-loop cost is
    # above the planned worst case, for trees too large to differentiate every leaf of (one trajectory with gains,
    # no nominal weight).
    scenarios: str = SCENARIOS[0]

    def __post_init__(self):
        if self.robust_model not in ROBUST_MODELS:
            raise OptionError(f"robust_model must be one of {', '.join(ROBUST_MODELS)}, got {self.robust_model!r}.")
        if self.policy not in POLICIES:
            raise OptionError(f"policy must be one of {', '.join(POLICIES)}, got {self.policy!r}.")
        if self.scenarios not in SCENARIOS:
            raise OptionError(f"scenarios must be one of {', '.join(SCENARIOS)}, got {self.scenarios!r}.")
        if self.scenarios == "active" and self.nominal_weight != 0:
            raise OptionError(REDUCED_NO_NOMINAL_WEIGHT)
        if self.scenarios == "active" and self.policy == "adaptive":
            raise OptionError(REDUCED_NO_ADAPTIVE)
        if not (isinstance(self.nominal_weight, (int, float)) and 0.0 <= self.nominal_weight < 1.0):
            raise OptionError(f"nominal_weight must be a number in [0, 1) (0: the worst case alone), got "
                              f"{self.nominal_weight!r}.")
        if self.beta_rule not in BETA_RULES:
            raise OptionError(f"beta_rule must be one of {', '.join(BETA_RULES)}, got {self.beta_rule!r}.")
        positive = ("alpha0", "alpha_max", "tol", "min_step", "reg_max", "reg_factor")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise OptionError(f"solver option {name} must be a positive finite number, got {v!r}.")
        if self.alpha_growth <= 1.0:
            raise OptionError(f"alpha_growth must be > 1, got {self.alpha_growth!r}.")
        if self.reg_factor <= 1.0:  # μ must grow past reg_max, or an indefinite Q_uu would loop for ever
            raise OptionError(f"reg_factor must be > 1, got {self.reg_factor!r}.")
        if self.alpha0 > self.alpha_max:
            raise OptionError(f"alpha0 ({self.alpha0}) must not exceed alpha_max ({self.alpha_max}).")
        if not (0.0 < self.armijo_b < 1.0 and 0.0 < self.backtrack_c < 1.0):
            raise OptionError("armijo_b and backtrack_c must lie in (0, 1).")
        if int(self.max_iter) != self.max_iter or self.max_iter < 0:
            raise OptionError(f"max_iter must be a non-negative integer, got {self.max_iter!r}.")
        if not (0.0 <= self.reg_min <= self.reg_init <= self.reg_max):
            raise OptionError("regularisation must satisfy 0 <= reg_min <= reg_init <= reg_max.")

    @classmethod
    def from_mapping(cls, values: dict) -> "SolverOptions":
        """Options from a dict (a config file), rejecting unknown names; the retired ones are translated with a
        :class:`FutureWarning` (:func:`retired`)."""
        values = retired(values)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise OptionError(f"unknown solver option(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}.")
        return cls(**values)


def retired(values: dict) -> dict:
    """``values`` without the retired options, each named in one warning sentence: ``backend`` (only "numba" was
    ever accepted there, and is what the solvers are; any other value is refused) and ``robust_model = "auto"``
    (the epigraph, which is the default now)."""
    values = dict(values)
    if "backend" in values:
        backend = values.pop("backend")
        if backend != "numba":
            raise OptionError(f"backend is retired (the kernels have one implementation, compiled with "
                              f"numba; the numpy reference lives in tests/reference_kernels.py), got {backend!r}: "
                              f"remove it.")
        warnings.warn('backend is retired and ignored (the kernels are always numba\'s): remove it.',
                      FutureWarning, stacklevel=3)
    if values.get("robust_model") == "auto":
        values["robust_model"] = "epigraph"
        warnings.warn('robust_model = "auto" is retired: it meant "epigraph", the default now; '
                      'leave it out (or set "lse" for the paper\'s log-sum-exp).', FutureWarning, stacklevel=3)
    return values


def ignored_options(options: SolverOptions, uncertain_resets: int) -> list[str]:
    """The options set away from their defaults that the solver :func:`solver_for` chooses does not read: the
    log-sum-exp's (:data:`LSE_OPTIONS`) where the epigraph plans the problem, and ``robust_model = "lse"`` itself
    where several uncertain resets make it the epigraph's (the scenario tree)."""
    if uncertain_resets == 0:  # no worst case to take: HS-DDP or classical DDP, which no option of either changes
        return []
    default = SolverOptions()
    lse = options.robust_model == "lse"
    if lse and uncertain_resets == 1:
        return []
    return (["robust_model"] if lse else []) + [name for name in LSE_OPTIONS
                                                if getattr(options, name) != getattr(default, name)]


def ignored_sentence(names: list[str], uncertain_resets: int) -> str:
    """What a warning says of :func:`ignored_options`' names."""
    said = ", ".join(names)
    if "robust_model" in names:
        return (f'{said}: robust_model "lse" (the paper\'s log-sum-exp) plans one uncertain reset; this problem has '
                f"{uncertain_resets}, which the epigraph solver plans (the scenario tree), and it does not read the "
                f"log-sum-exp's options")
    return (f'{said}: {"an option" if len(names) == 1 else "options"} of robust_model "lse" (the paper\'s '
            f"log-sum-exp), which the epigraph solver that plans this problem does not read: leave "
            f'{"it" if len(names) == 1 else "them"} out, or set robust_model = "lse"')


#: Why the log-sum-exp model refuses an initial-state box: its robust update (eqs. 17-24) takes the max over d at the
#: reset, after which every control is the minimiser for that d (min over u_{m+1:n-1} inside the max); an x0 error is
#: not observed as a branch (the same laws act under every δ), and it acts before any control: there is no reset at
#: which its vertices' value functions could be joined, and a reset at step 0 would let every control adapt to δ.
X0_BOX_NEEDS_EPIGRAPH = ('an initial-state box (x0_box) needs the epigraph form: the log-sum-exp model (robust_model '
                         '"lse") joins the vertices\' value functions at a reset, after which the controls adapt to d, '
                         'and an x0 error is observed by no reset (every start shares the same laws); leave '
                         'robust_model out (the default, "epigraph") or drop the box.')


def solver_for(options: SolverOptions, uncertain_resets: int) -> str:
    """"epigraph" or "lse": which solver plans a problem with ``uncertain_resets`` uncertain resets under
    ``options`` (several: always the scenario tree's epigraph; none: the DDP of :mod:`rh_ddp.solvers.lse`, HS-DDP
    or classical DDP; one: ``robust_model``). Refuses, in one sentence, an option that only the epigraph honours
    when the log-sum-exp is chosen for an uncertain reset; warns (:class:`IgnoredOptionWarning`) of the options the
    chosen solver does not read (:func:`ignored_options`)."""
    ignored = ignored_options(options, uncertain_resets)
    if ignored:
        warnings.warn(ignored_sentence(ignored, uncertain_resets) + ".", IgnoredOptionWarning, stacklevel=4)
    if uncertain_resets > 1:
        return "epigraph"
    if uncertain_resets == 0:
        return "lse"
    if options.robust_model == "lse":
        if options.nominal_weight > 0:
            raise OptionError('nominal_weight needs the epigraph form: leave robust_model out (the default, '
                              '"epigraph") or set nominal_weight to 0 with robust_model "lse".')
        if options.policy == "adaptive":
            raise OptionError('policy "adaptive" is built by the epigraph form: leave robust_model out (the default, '
                              '"epigraph") or use policy "trajectory" with robust_model "lse".')
        if options.scenarios == "active":
            raise OptionError('scenarios "active" reduces the epigraph form\'s scenario tree: leave robust_model out '
                              '(the default, "epigraph") or set scenarios to "all" with robust_model "lse".')
    return options.robust_model
