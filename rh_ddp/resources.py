r"""How much memory a plan needs, estimated from its sizes before anything is allocated, and how much the machine has.

``rh-ddp plan`` solves HS-DDP (D = {0}), then RH-DDP (every vertex of D), then rolls both policies out on a grid
over D. Every array those steps allocate is a multiple of the horizon n (or n × the number of rollouts) with the
dimensions nx (state), ndx (its tangent space), nu (controls), nd (disturbance), so the memory is known from the
config's sizes alone. :mod:`rh_ddp.config` compares the estimates with :func:`available_bytes` and refuses, naming
the key, a config that cannot fit, before it builds or rolls anything out.

What is counted (float64 entries; v rollouts per line-search trial, the vertices of D):

- one solve (from ``rh_ddp/solver.py`` and ``rh_ddp/rollout.py``): held throughout, the warm
  start (states (n+1)·nx, controls n·nu, gains n·nu·ndx), the backward pass's gains and feed-forward steps, the
  accepted iterate's gains, and the accepted and the trial rollouts under every vertex (2·v·((n+1)·nx + n·nu)); on
  top of that the largest of the phases' temporaries: the backward pass's cost derivatives (l_x, l_u, l_xx
  ndx×ndx, l_uu, l_ux per node) and dynamics Jacobians (f_x ndx×ndx, f_u ndx×nu per node, three times: the
  stacked arrays, and a mode's per-node list with its ``np.stack`` while they are filled), costing v rollouts
  (eq. (2) flattens the states and takes their differences to the reference, :func:`costing_entries`), or the
  returned result (every vertex's trajectory, the worst one and κ; its gains are the accepted ones).
- the plan (:func:`plan_bytes`): the RH-DDP solve while HS-DDP's result is kept (HS-DDP's own solve, with one
  rollout, is smaller), and the evaluation (:func:`evaluation_bytes`): grid^nd closed-loop rollouts for each of the
  two policies, kept with their costs (g·((n+1)·nx + n·nu + 1) each), costing them, the grid itself, and the
  report's lists and JSON text (about :data:`REPORT_BYTES_PER_NUMBER` a number), next to both results.

Everything gets :data:`OVERHEAD_PERCENT` more for what is not counted (Python objects, Pinocchio's scratch data,
the allocator), plus :data:`FIXED_BYTES` that do not depend on the size. The Riccati recursion's and the rollouts'
per-step work arrays are O(nx²) or O(rollouts·nx), not O(n), and are ignored. Counts are Python integers, so a
horizon of 2^63 − 1 or a 10^12-point grid is estimated, not overflowed.

A problem whose resets are uncertain at several steps is planned over its scenario tree: its leaves are every
combination of the resets' vertices, each a rollout of the whole horizon, so a tree counts as a set of that many
vertices (:func:`problem_size` reads the sizes off any :class:`~rh_ddp.problem.HybridProblem`), and its evaluation
grid has one axis per disturbance component, at most :data:`MAX_GRID_AXES` (NumPy's broadcasting takes no more).
:func:`check_fits` is the one refusal every entry point uses: ``rh-ddp plan`` and ``batch`` through the config, and
the demos, whose sizes come from their flags.

The estimates are upper bounds by construction (every array the solves and the evaluation hold at their peak,
counted at once), meant to be checked against NumPy's measured allocations (tracemalloc) on a real plan such as the
Solo12 landing: an estimate that falls below the measured peak is a bug of this module, one far above it refuses
plans that would fit.
"""

from __future__ import annotations

import math
import os
import resource
from dataclasses import dataclass
from math import prod
from pathlib import Path

from .errors import RhDdpError


class ResourceError(RhDdpError):
    """A task that needs more memory than the machine has, or a grid of more axes than NumPy takes."""

#: Bytes of one array entry (float64).
ENTRY_BYTES = 8
#: Memory not counted entry by entry (Python objects, Pinocchio data, allocator slack), in percent of the rest.
OVERHEAD_PERCENT = 10
#: The plan's report holds every grid point's d and both costs as Python lists, then as JSON text, in the result
#: file's metadata (a NumPy unicode array: 4 bytes a character): about this many bytes per number.
REPORT_BYTES_PER_NUMBER = 160
#: What a solve allocates once whatever its size: numba's kernels, loaded or compiled, and the modules the solve
#: imports (tracemalloc: about 40 MiB in a fresh process).
FIXED_BYTES = 64 * 2 ** 20
#: Axes of an evaluation grid (one a disturbance component): what NumPy's broadcasting of the axes takes.
MAX_GRID_AXES = 32
#: A cgroup or rlimit value at least this large means "no limit".
_UNLIMITED = 2 ** 60


@dataclass(frozen=True)
class PlanSize:
    """The sizes that fix a plan's memory: horizon n, state nx, tangent ndx, controls nu, disturbance nd, the
    vertices of D (rollouts per line-search trial) and the evaluation grid's points per axis of D."""

    horizon: int
    nx: int
    ndx: int
    nu: int
    nd: int
    vertices: int
    grid: int

    @property
    def grid_rollouts(self) -> int:
        """grid^nd: the closed-loop rollouts of the evaluation (a Python integer, however large)."""
        return self.grid ** self.nd


def trajectory_entries(size: PlanSize) -> int:
    """One rollout: states (n+1)·nx and controls n·nu."""
    n = size.horizon
    return (n + 1) * size.nx + n * size.nu


def gain_entries(size: PlanSize) -> int:
    """One set of feedback gains, n·nu·ndx."""
    return size.horizon * size.nu * size.ndx


def costing_entries(size: PlanSize, rollouts: int) -> int:
    """Costing ``rollouts`` trajectories by eq. (2): ``ManifoldRunningCost.value`` copies the (non-contiguous) states
    and the broadcast reference to flat arrays of nx entries a node each and takes their tangent difference (ndx),
    then the controls' weighted products: n·(2 nx + ndx + nu + 4) entries a rollout."""
    return rollouts * size.horizon * (2 * size.nx + size.ndx + size.nu + 4)


def result_entries(size: PlanSize, vertices: int) -> int:
    """A SolveResult of a solve with ``vertices`` rollouts: every vertex's states, the worst trajectory, its gains
    and κ."""
    n = size.horizon
    return vertices * (n + 1) * size.nx + trajectory_entries(size) + gain_entries(size) + n * size.nu


def _solve_entries(size: PlanSize, vertices: int) -> int:
    """Peak entries of one DDP solve with ``vertices`` rollouts per trial: what it holds throughout, plus the
    largest phase (module docstring)."""
    n, ndx, nu = size.horizon, size.ndx, size.nu
    gains = gain_entries(size)
    held = (trajectory_entries(size) + gains       # the warm start, copied by solve()
            + gains + n * nu                       # the backward pass's K and κ
            + gains                                # the gains the accepted iterate was rolled out with
            + 2 * vertices * trajectory_entries(size))  # the accepted and the trial rollouts, every vertex
    backward = (n * (ndx + nu + ndx * ndx + nu * nu + nu * ndx)  # l_x, l_u, l_xx, l_uu (made contiguous), l_ux
                + 3 * n * (ndx * ndx + ndx * nu))               # f_x, f_u: stacked, and a mode's list + np.stack
    returned = result_entries(size, vertices) - gains  # the result's gains are the accepted ones, held already
    return held + max(backward, costing_entries(size, vertices), returned)


def _bytes(entries: int) -> int:
    """Bytes of ``entries`` float64 entries with the overhead, in integers (no float overflow for absurd sizes)."""
    return -(-entries * ENTRY_BYTES * (100 + OVERHEAD_PERCENT) // 100)


def plan_bytes(size: PlanSize) -> int:
    """Peak memory of the plan's two solves: RH-DDP's while HS-DDP's result is kept (HS-DDP's is smaller)."""
    return FIXED_BYTES + _bytes(max(_solve_entries(size, 1),
                                    result_entries(size, 1) + _solve_entries(size, size.vertices)))


def evaluation_bytes(size: PlanSize) -> int:
    """Peak memory of the closed-loop evaluation on the grid, with both results kept."""
    g = size.grid_rollouts
    n = size.horizon
    results = result_entries(size, 1) + result_entries(size, size.vertices)
    kept = 2 * g * ((n + 1) * size.nx + n * size.nu + 1)  # both policies' rollouts and costs (Evaluation)
    grid = 3 * g * size.nd                                 # the meshgrid, the grid array, evaluate's checked copy
    report_bytes = REPORT_BYTES_PER_NUMBER * g * (size.nd + 2)
    return FIXED_BYTES + _bytes(results + kept + costing_entries(size, g) + grid + -(-report_bytes // ENTRY_BYTES))


def problem_size(problem, grid: int) -> PlanSize:
    """The sizes of a :class:`~rh_ddp.problem.HybridProblem`'s plan with ``grid`` evaluation points per disturbance
    axis: its scenario tree's leaves (the product of each uncertain reset's vertices) as the vertices."""
    resets = problem.uncertain_resets
    nd = sum(seg.node.disturbances.nd for seg in resets)
    leaves = prod(seg.node.disturbances.num_vertices for seg in resets) if resets else 1
    return PlanSize(problem.horizon, problem.nx, problem.ndx, problem.nu, nd, leaves, grid)


def check_fits(size: PlanSize, what: str, grid_what: str | None = None) -> None:
    """:class:`ResourceError` (one sentence beginning with ``what``, the input that set the sizes, e.g. a flag) if
    the plan's solves or its grid evaluation (``grid_what``: what sets the grid, if not ``what``) need more memory
    than :func:`available_bytes`, or the grid more than :data:`MAX_GRID_AXES` axes; called before any work."""
    scenarios = (f"{format_count(size.vertices)} scenarios (every combination of the uncertain resets' vertices) "
                 f"of n = {size.horizon} steps")
    if size.nd > MAX_GRID_AXES:
        raise ResourceError(f"{what}: nd = {size.nd} disturbance components in all, so {scenarios} and an "
                            f"evaluation grid of {size.nd} axes, more than the {MAX_GRID_AXES} NumPy takes; plan "
                            f"fewer uncertain resets at a time.")
    available = available_bytes()
    if available is None:
        return
    have = f"more than the {format_bytes(available)} this machine has available"
    need = plan_bytes(size)
    if need > available:
        raise ResourceError(f"{what}: the robust solve rolls out {scenarios} at every line-search trial and needs "
                            f"about {format_bytes(need)}, {have}; plan fewer uncertain resets or a shorter horizon.")
    need = evaluation_bytes(size)
    if need > available:
        raise ResourceError(f"{grid_what or what}: the evaluation rolls both policies out on {size.grid}^{size.nd} "
                            f"= {format_count(size.grid_rollouts)} grid points of n = {size.horizon} steps and needs "
                            f"about {format_bytes(need)}, {have}; plan fewer uncertain resets.")


# -- the machine -------------------------------------------------------------------------------------------------
def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024  # kB
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _read_int(path: str) -> int | None:
    try:
        text = Path(path).read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None  # cgroup v2 writes "max" for no limit


def _cgroup_headroom() -> int | None:
    """The memory limit of the process's cgroup minus its usage (v2, then v1), when there is a limit: inside a
    container MemAvailable reports the host's memory, but the cgroup's limit is what the process may use."""
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        limit, usage = _read_int(limit_file), _read_int(usage_file)
        if limit is not None and limit < _UNLIMITED and usage is not None:
            return max(limit - usage, 0)
    return None


def _address_space_headroom() -> int | None:
    """``ulimit -v`` (RLIMIT_AS) minus the process's current virtual size, when such a limit is set."""
    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (OSError, ValueError):
        return None
    if soft == resource.RLIM_INFINITY or soft >= _UNLIMITED:
        return None
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return max(soft - int(line.split()[1]) * 1024, 0)
    except (OSError, ValueError, IndexError):
        pass
    return soft


def available_bytes() -> int | None:
    """The memory this process can still allocate: /proc/meminfo's MemAvailable (else ``os.sysconf``'s available
    physical pages), lowered by a cgroup memory limit or an address-space rlimit where one is set; None if
    nothing can be read (then no estimate is refused)."""
    known = [b for b in (_meminfo_available(), _cgroup_headroom(), _address_space_headroom()) if b is not None]
    return min(known) if known else None


def format_bytes(count: int) -> str:
    """``count`` bytes in binary units to two or three significant digits: "96 GiB", "4.1e+05 EiB"."""
    if count >= 2 ** 1000:  # beyond what a float holds
        return f"2^{count.bit_length() - 1} bytes"
    units = ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB")
    exponent = min((max(count, 1).bit_length() - 1) // 10, len(units) - 1)
    value = count / 2 ** (10 * exponent)
    return f"{value:.3g} {units[exponent]}"


def format_count(count: int) -> str:
    """A count of rollouts for a message: exact below a million, else "10^12" or "1.2×10^13"."""
    if count < 10 ** 6:
        return str(count)
    digits = int(math.log10(count))  # math.log10 takes integers of any size
    if digits > 300:
        return f"about 10^{digits}"
    while 10 ** (digits + 1) <= count:  # the float logarithm may be off by one near a power of ten
        digits += 1
    while 10 ** digits > count:
        digits -= 1
    if count == 10 ** digits:
        return f"10^{digits}"
    return f"{count / 10 ** digits:.2g}×10^{digits}"
