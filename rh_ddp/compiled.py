r"""The optional compiled contact node: :class:`rh_ddp.legged.ContactDynamics`'s ``step`` and ``jacobians`` on the
path through Pinocchio's constraint dynamics (independent 3-D point contacts, 6-D contacts, free flight), and on the
path of planar contacts (:class:`rh_ddp.legged.point_rows.PointContactRows` with its rows fixed: the two-link walker), in one
call each, built at install from ``csrc/contact_node.cpp`` (setup.py). Solo8's redundant point contacts, whose rows
are chosen afresh at each configuration, stay on the Python path.

It computes what the Python methods compute, with the same Pinocchio routines (``constraintDynamics``,
``computeConstraintDynamicsDerivatives``, ``integrate``, ``dIntegrate`` of libpinocchio_default), the Euler step on
the manifold of :class:`rh_ddp.legged.ContactDynamics` (semi-implicit or explicit, its module docstring gives both
steps and their Jacobians)

(the same numbers to rounding, ~1e-15, tests/test_compiled_node.py); for planar contacts v̇ and its derivatives are
PointContactRows's, from the same Pinocchio routines in C++ (``forwardDynamics`` on the kept rows,
``computeRNEADerivatives`` with the forces as external ones, ``getFrameAccelerationDerivatives``) and an LU solve
of the same KKT system. What it saves is Python's per-call overhead:
argument checks, the split of x, copies and the bindings' conversions, about two thirds of a Solo12 node
(``python -m benchmarks.compiled_nodes``).

Beyond one node, what an iteration repeats over the horizon is one call per segment or per stack (issue 16):
:meth:`ContactNode.jacobians_along` (every node's f_x, f_u), :meth:`ContactNode.closed_loop` (the rollouts of the
line search and of the grid evaluations through a segment, u = ū + K (x ⊖ x̄) + εκ clipped, then the step), and for
any Pinocchio model :func:`frame_translations` (the fall rules' frame heights), :func:`state_difference`,
:func:`state_integrate` and :func:`quadratic_state_derivatives` (a floating base's ⊖, ⊕ and the quadratic costs'
derivatives along a trajectory). Each returns None (or False) where it cannot serve, and the caller's Python loop
computes the same numbers. :class:`ImpactNode` is the impact reset's part in one call: the rigid impact onto point
contacts on fixed rows and its "keep" projection, with their Jacobians (:mod:`rh_ddp.legged.impact`).

It is used only when it was built and was compiled against the Pinocchio that is imported (its headers' version is
pin's version; a module compiled against another one would run on mismatched data structures), and not when the
environment variable ``RH_DDP_NO_COMPILED`` is set (to anything but ``0``) when rh-ddp is imported. Otherwise
:func:`contact_node` returns None and the Python path computes the same numbers. :func:`status` says which.

A damaged module file (truncated, overwritten) would not raise ImportError: the dynamic loader maps it and the
process dies of a bus error or a segmentation fault. So the file is checked before it is loaded: against the
SHA-256 that setup.py recorded beside it when it built it (``_contact_node.sha256``), or, for a module without a
record (built in place by hand), by loading it once in a child process, whose verdict is kept per file content in
the user's cache folder (``$XDG_CACHE_HOME/rh-ddp``, else ``~/.cache/rh-ddp``). A file that fails is not loaded:
one line on stderr, and the Python path.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin  # first: the extension's libpinocchio_default and libboost_python are then the loaded ones

DISABLE_VARIABLE = "RH_DDP_NO_COMPILED"
MODULE_NAME = "rh_ddp._contact_node"
#: Beside the module: the SHA-256 of the file setup.py built (its hex digest on the first line).
RECORD_SUFFIX = ".sha256"
#: Seconds the one-time child-process load of a module without a record may take.
PROBE_TIMEOUT = 120


def file_digest(path: Path) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def record_path(module_file: Path) -> Path:
    """Where the build records the checksum of the module file ``module_file``."""
    return module_file.with_name(module_file.name.partition(".")[0] + RECORD_SUFFIX)


def _probe_cache(digest: str) -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rh-ddp" / f"compiled-probe-{digest}"


def _probe(module_file: Path, digest: str) -> str | None:
    """Load the module in a child process (once per file content, the verdict cached): None if it loads, else why
    not."""
    cached = _probe_cache(digest)
    try:
        verdict = cached.read_text()
        return None if verdict == "ok" else verdict
    except OSError:
        pass
    code = ("import importlib.util, sys, pinocchio; "
            f"spec = importlib.util.spec_from_file_location({MODULE_NAME!r}, sys.argv[1]); "
            "spec.loader.exec_module(importlib.util.module_from_spec(spec))")
    try:
        child = subprocess.run([sys.executable, "-c", code, str(module_file)], capture_output=True,
                               timeout=PROBE_TIMEOUT, env=dict(os.environ, **{DISABLE_VARIABLE: "1"}))
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"loading it in a child process failed ({err})"
    if child.returncode == 0:
        verdict = "ok"
    elif child.returncode < 0:
        verdict = f"loading it killed a child process ({_signal_name(-child.returncode)})"
    else:
        lines = child.stderr.decode(errors="replace").strip().splitlines()
        verdict = f"it does not load ({lines[-1] if lines else f'exit status {child.returncode}'})"
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        temporary = cached.with_name(f"{cached.name}.{os.getpid()}.tmp")
        temporary.write_text(verdict)
        os.replace(temporary, cached)
    except OSError:  # no writable cache: the probe runs again next time
        pass
    return None if verdict == "ok" else verdict


def _signal_name(number: int) -> str:
    import signal

    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _damage(module_file: Path) -> str | None:
    """Why the module file must not be loaded into this process (damaged), or None."""
    try:
        digest = file_digest(module_file)
    except OSError as err:
        return f"{module_file} cannot be read ({err.strerror or err})"
    record = record_path(module_file)
    try:
        recorded = record.read_text().split()[0]
    except (OSError, IndexError):
        recorded = None
    if recorded is not None:
        return None if recorded == digest else (f"{module_file} is damaged (its SHA-256 is not the one recorded "
                                                f"in {record.name} when it was built)")
    why = _probe(module_file, digest)
    return None if why is None else f"{module_file} is damaged: {why}"


def _load():
    """(the extension module or None, why not)."""
    if os.environ.get(DISABLE_VARIABLE, "") not in ("", "0"):
        return None, f"disabled ({DISABLE_VARIABLE} is set)"
    spec = importlib.util.find_spec(MODULE_NAME)
    if spec is None or spec.origin is None:
        return None, f"not available (no module named {MODULE_NAME!r}: it was not built)"
    damage = _damage(Path(spec.origin))
    if damage is not None:
        print(f"rh-ddp: note: the compiled contact node {damage}; the Python path is used (reinstall rh-ddp to "
              f"rebuild it).", file=sys.stderr)
        return None, f"not loaded ({damage})"
    try:
        from rh_ddp import _contact_node
    except ImportError as err:  # not built (no compiler at install), or built against libraries not present
        return None, f"not available ({err})"
    if _contact_node.PINOCCHIO_VERSION != pin.__version__:
        return None, (f"compiled against Pinocchio {_contact_node.PINOCCHIO_VERSION}, but Pinocchio "
                      f"{pin.__version__} is installed")
    return _contact_node, None


_MODULE, _WHY_NOT = _load()


def available() -> bool:
    """Whether ContactDynamics uses the compiled node in this process."""
    return _MODULE is not None


def status() -> str:
    """One line: the compiled node in use, or why not."""
    if _MODULE is None:
        return f"compiled contact node: {_WHY_NOT}; the Python path is used"
    return f"compiled contact node: in use (Pinocchio {_MODULE.PINOCCHIO_VERSION})"


class ContactNode:
    """One ContactDynamics mode's compiled node: its own pinocchio.Data and copies of the rigid constraint models.

    :meth:`step` and :meth:`jacobians` return None, having computed nothing, when x or u is not a finite 1-D float64
    C-contiguous array of the right length; the caller then takes the Python path, which converts or raises.
    """

    def __init__(self, module, model: pin.Model, constraint_models, B: np.ndarray, dt: float,
                 semi_implicit: bool = True):
        self._bind(module, "", model, B)
        self._node = module.make(model, constraint_models, np.ascontiguousarray(B, dtype=float), float(dt),
                                 bool(semi_implicit))

    def _bind(self, module, prefix: str, model: pin.Model, B: np.ndarray):
        """The node kind's entry points (``prefix``: "" or "rows_") and the mode's dimensions."""
        self.nx, self.ndx, self.nu = model.nq + model.nv, 2 * model.nv, B.shape[1]
        self._step, self._jacobians = getattr(module, prefix + "step"), getattr(module, prefix + "jacobians")
        # an older build in place may lack the segment-wise calls: the Python loops then serve
        self._jacobians_along = getattr(module, prefix + "jacobians_along", None)
        self._forces_along = getattr(module, prefix + "forces_along", None)
        self._closed_loop = getattr(module, prefix + "closed_loop", None)

    def step(self, x, u) -> np.ndarray | None:
        out = np.empty(self.nx)
        return out if self._step(self._node, x, u, out) else None

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray] | None:
        f_x, f_u = np.empty((self.ndx, self.ndx)), np.empty((self.ndx, self.nu))
        return (f_x, f_u) if self._jacobians(self._node, x, u, f_x, f_u) else None

    def jacobians_along(self, xs, us) -> tuple[np.ndarray, np.ndarray] | None:
        """(f_x (T, ndx, ndx), f_u (T, ndx, nu)) at every row of xs (T, nx), us (T, nu), in one call."""
        if self._jacobians_along is None:
            return None
        T = len(xs)
        f_x, f_u = np.empty((T, self.ndx, self.ndx)), np.empty((T, self.ndx, self.nu))
        return (f_x, f_u) if self._jacobians_along(self._node, T, xs, us, f_x, f_u) else None

    def forces_along(self, xs, us, nforces: int) -> np.ndarray | None:
        """The contact forces (T, nforces) at every row of xs (T, nx), us (T, nu) in one call, as the node's forward
        leaves them (NaN rows where an input is not finite); None where this build lacks the call or the arrays are
        not float64 C-contiguous (the caller loops)."""
        if self._forces_along is None:
            return None
        out = np.empty((len(xs), nforces))
        return out if self._forces_along(self._node, len(xs), xs, us, out) else None

    def closed_loop(self, X, U, lo: int, hi: int, xs, us, Ks, kappas, step: float, bounds) -> bool:
        """The rows of X (b, n+1, nx) rolled from node lo to hi in place under u_k = us[k] + Ks[k] (x_k ⊖ xs[k]) +
        step kappas[k], clipped to ``bounds`` (lower, upper) stacked over nodes or None; U (b, n, nu) gets the
        controls. False, having done nothing, where the arrays are not float64 C-contiguous (the caller loops)."""
        if self._closed_loop is None:
            return False
        lower, upper = (None, None) if bounds is None else bounds
        b, n = X.shape[0], U.shape[1]
        return bool(self._closed_loop(self._node, X, U, b, n, int(lo), int(hi), xs, us, Ks, kappas, float(step),
                                      lower, upper))


class RowsNode(ContactNode):
    """One planar (fixed-rows) ContactDynamics mode's compiled node: what :class:`rh_ddp.legged.point_rows.PointContactRows`
    computes (its KKT system on the kept world rows of each contact point, Baumgarte terms with the anchors, the
    implicit-function theorem on its residuals), then the same f_x, f_u; None back as for :class:`ContactNode`."""

    def __init__(self, module, model: pin.Model, frame_ids, axes, anchors, Kp: float, Kd: float, B: np.ndarray,
                 dt: float, semi_implicit: bool = True):
        self._bind(module, "rows_", model, B)
        # a fresh writable copy: the module reads the anchors through a writable buffer (an (n, 3) array)
        anchors = None if anchors is None else np.array(anchors, dtype=float).reshape(len(frame_ids), 3)
        self._node = module.make_rows(model, [int(f) for f in frame_ids], [int(a) for a in axes], anchors,
                                      float(Kp), float(Kd), np.ascontiguousarray(B, dtype=float), float(dt),
                                      bool(semi_implicit))


class ImpactNode:
    """A rigid impact onto point contacts on fixed world rows in one call, and its "keep" projection:
    :class:`rh_ddp.legged.impact._ImpulseProjector`'s v = argmin ½ (v − w)ᵀ M (v − w) subject to J v = 0 on the
    rows and K v = K w on the held coordinates ``kept`` (none: the rigid impact v = Π w), with ∂v/∂w and ∂v/∂q,
    from one KKT system and the Pinocchio routines of :class:`rh_ddp.legged.point_rows.PointContactRows` (the same
    numbers to rounding), on a node of its own (its own pinocchio.Data)."""

    def __init__(self, module, model: pin.Model, frame_ids, axes, kept=()):
        self.nv = model.nv
        self._impact = module.rows_impact
        self._node = module.make_impact(model, [int(f) for f in frame_ids], [int(a) for a in axes],
                                        [int(c) for c in kept])

    def project(self, q, w, derivatives: bool = True):
        """(v, ∂v/∂q at fixed w (None without ``derivatives``), ∂v/∂w), or None, having computed nothing, when q or
        w is not a finite 1-D float64 C-contiguous array of the right length (the caller takes the Python path)."""
        nv = self.nv
        v, v_w = np.empty(nv), np.empty((nv, nv))
        v_q = np.empty((nv, nv)) if derivatives else None
        return (v, v_q, v_w) if self._impact(self._node, q, w, v, v_w, v_q) else None

    def velocity(self, q, w) -> np.ndarray | None:
        """v alone (:meth:`project`'s first output, one right-hand side), or None as for :meth:`project`."""
        v = np.empty(self.nv)
        return v if self._impact(self._node, q, w, v, None, None) else None


def impact_node(model: pin.Model, frame_ids, axes, kept=()) -> ImpactNode | None:
    """The compiled impact onto the fixed world rows ``axes`` of each frame, holding the velocity coordinates
    ``kept``, or None when the compiled node is not in use (:func:`status`) or is an older build without it."""
    if not _has_integrators() or not hasattr(_MODULE, "make_impact"):
        return None
    return ImpactNode(_MODULE, model, frame_ids, axes, kept)


def _has_integrators() -> bool:
    """Whether the module in use takes the Euler step's kind (an older build in place has explicit Euler only)."""
    return _MODULE is not None and "semi_implicit" in getattr(_MODULE, "INTEGRATORS", "").split()


def rows_node(model: pin.Model, frame_ids, axes, anchors, Kp: float, Kd: float, B: np.ndarray,
              dt: float, semi_implicit: bool = True) -> RowsNode | None:
    """The compiled node for point contacts on fixed world rows ``axes`` of each frame (planar contacts: x and z),
    ``anchors`` the world points (n_frames, 3) or None (velocity level), or None when the compiled node is not in
    use (:func:`status`) or was built from a source without the planar node or the integrators (an older build in
    place). ``semi_implicit``: the Euler step's configuration update, q' = q ⊕ Δt v' (else q ⊕ Δt v)."""
    if not _has_integrators() or not hasattr(_MODULE, "make_rows"):
        return None
    return RowsNode(_MODULE, model, frame_ids, axes, anchors, Kp, Kd, B, dt, semi_implicit)


def contact_node(model: pin.Model, constraint_models, B: np.ndarray, dt: float,
                 semi_implicit: bool = True) -> ContactNode | None:
    """The compiled node for these constraint models (``pin.StdVec_RigidConstraintModel``, anchors and Baumgarte
    gains set), or None when the compiled node is not in use (:func:`status`) or is an older build without the
    integrators. ``semi_implicit`` as for :func:`rows_node`."""
    if not _has_integrators():
        return None
    return ContactNode(_MODULE, model, constraint_models, B, dt, semi_implicit)


def frame_translations(model: pin.Model, frame: int, X: np.ndarray) -> np.ndarray | None:
    """The world position (N, 3) of frame id ``frame`` at the configurations of the states X (N, nx), NaN where a
    state is not finite, in one call; None when the compiled node is not in use (or is an older build without
    this call) or X is not float64 C-contiguous: the caller loops in Python."""
    function = _function("frame_translations")
    if function is None:
        return None
    out = np.empty((len(X), 3))
    return out if function(model, int(frame), X, len(X), out) else None


def _function(name: str):
    """The extension's function ``name``, or None when the node is not in use or is an older build without it."""
    return getattr(_MODULE, name, None)


def state_difference(model: pin.Model, X0: np.ndarray, X1: np.ndarray) -> np.ndarray | None:
    """[difference(q0, q1); v1 − v0] (N, 2 nv) for the rows of X0, X1 (N, nx), in one call; None as for
    :func:`frame_translations`."""
    function = _function("state_difference")
    if function is None:
        return None
    out = np.empty((len(X0), 2 * model.nv))
    return out if function(model, X0, X1, len(X0), out) else None


def state_integrate(model: pin.Model, X: np.ndarray, DX: np.ndarray) -> np.ndarray | None:
    """[integrate(q, dq); v + dv] (N, nx) for the rows of X (N, nx), DX (N, 2 nv), in one call; None as for
    :func:`frame_translations`."""
    function = _function("state_integrate")
    if function is None:
        return None
    out = np.empty((len(X), model.nq + model.nv))
    return out if function(model, X, DX, len(X), out) else None


def quadratic_state_derivatives(model: pin.Model, W: np.ndarray, x_ref: np.ndarray,
                                X: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(l_x (T, ndx), l_xx (T, ndx, ndx)) of r' W r, r = x ⊖ x_ref, at the T rows of X, in one call (2 J' W r and
    2 J' W J with J = ∂r/∂x from ``dDifference``); None as for :func:`frame_translations`."""
    function = _function("quadratic_state_derivatives")
    if function is None:
        return None
    ndx = 2 * model.nv
    l_x, l_xx = np.empty((len(X), ndx)), np.empty((len(X), ndx, ndx))
    return (l_x, l_xx) if function(model, W, x_ref, X, len(X), l_x, l_xx) else None
