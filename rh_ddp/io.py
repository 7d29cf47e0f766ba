"""Saving and loading solve results as numpy ``.npz`` files: no pickles, atomic writes, bit-exact round trips.

A result file holds every array of a :class:`rh_ddp.SolveResult` (``xs``, ``us``, ``Ks``, ``kappas``, the
vertices, every vertex's cost and trajectory), the iteration history as one array per field, the status, and a
JSON string of metadata (for example the config that reproduces the solve). Strings are stored as numpy unicode
arrays, so :func:`load_result` reads with ``allow_pickle=False``. :func:`save_results` / :func:`load_results` keep
several results in one file (``rh-ddp plan`` stores HS-DDP's beside RH-DDP's), each under its own name prefix, and
a result's augmented-Lagrangian multipliers travel with it, and so does a policy that adapts to the impact
(``adaptive_xs`` (L, n+1, nx), ``adaptive_us`` (L, n, nu), ``adaptive_Ks`` (L, n, nu, ndx), ``adaptive_reset_steps``
(R,) and one ``adaptive_vertices_<j>`` (v_j, nd_j) an uncertain reset: :mod:`rh_ddp.adaptive_policy`). A plan's file may also hold each result's contact forces
(``<prefix>contact_forces``, (cases, n, frames, 3) float64, with ``metadata["contact_forces"]`` naming the frames
and the cases' d), read by :func:`load_contact_forces` with the same distrust.

Reading trusts nothing in the file. The loaders open the zip archive themselves, check ``format_version`` (this
rh-ddp reads version 1), and read only the members they need, each checked from its ``.npy`` header before
anything is allocated: present, of the expected dtype (float64 numbers, integers, booleans or unicode strings;
never objects, so never pickles), of the expected rank, declaring exactly the bytes the member holds, and no larger
than the machine's memory. Then each array's shape is checked against the others (``xs`` (n+1, nx), ``us`` (n, nu),
``Ks`` (n, nu, ndx), ``kappas`` (n, nu), ``vertices`` (v, nd), ``vertex_costs`` (v,), ``vertex_xs``
(v, n+1, nx), one (iterations,) column a history field, one vector a multiplier), the JSON members are parsed and
type-checked, and the values are checked: no stored number is NaN; the trajectories, controls, gains, vertices,
multipliers, step size α, penalty and solve time are finite; only a *failed* solve's ``worst_cost``,
``vertex_costs`` and ``constraint_violation`` may be +Inf (the solver reports a rollout that diverged that way,
beside a finite trajectory); the iteration history, which is only reported, may hold ±Inf. Any failure raises
:class:`ResultFileError` (defined in :mod:`rh_ddp.outputs`, which writes the files) with one sentence naming the
file and the member.

Writes go through :mod:`rh_ddp.outputs`: a temporary file in the destination folder, flushed and synced, then
published in one atomic step (a hard link that fails if the name exists, or ``os.replace`` with ``force=True``):
an interrupted or failed write never leaves half a file, and an existing file (or symbolic link) is not
overwritten unless ``force=True``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .outputs import ResultFileError
from .outputs import write_atomically as write_output
from .solvers.base import IterationInfo, SolveResult, SolverStatus

FORMAT_VERSION = 1
_ARRAYS = ("xs", "us", "Ks", "kappas", "vertices", "vertex_costs", "vertex_xs")
_SCALARS = ("worst_cost", "worst_vertex", "iterations", "solve_time_s", "alpha", "constraint_violation")
# each history column is stored with the type IterationInfo declares for it, and read back as that type
_HISTORY_DTYPES = {f.name: {"bool": bool, "int": int, "float": float}[getattr(f.type, "__name__", f.type)]
                   for f in fields(IterationInfo)}


def write_atomically(path: Path, write, force: bool = False, suffix: str = "") -> Path:
    """Call ``write(file_object)`` on a temporary file beside ``path``, then publish it as ``path`` under the one
    overwrite rule of :mod:`rh_ddp.outputs` (``suffix`` is accepted for compatibility and unused)."""
    return write_output(path, write, force=force, what="result file")


def result_arrays(result: SolveResult, prefix: str = "") -> dict[str, np.ndarray]:
    """The named arrays that store ``result`` (every name prefixed by ``prefix``, so a file can hold several)."""
    arrays = {name: np.asarray(getattr(result, name)) for name in _ARRAYS}
    arrays.update({name: np.asarray(getattr(result, name)) for name in _SCALARS})
    arrays["status"] = np.asarray(result.status.value)
    arrays["message"] = np.asarray(result.message)
    for f in fields(IterationInfo):
        arrays["history_" + f.name] = np.asarray([getattr(h, f.name) for h in result.history],
                                                 dtype=_HISTORY_DTYPES[f.name])
    adaptive = result.adaptive_policy
    if adaptive is not None:  # the policy that adapts to the impact: one reference and gain set a leaf
        arrays["adaptive_xs"], arrays["adaptive_us"], arrays["adaptive_Ks"] = adaptive.xs, adaptive.us, adaptive.Ks
        arrays["adaptive_reset_steps"] = np.asarray(adaptive.reset_steps, dtype=np.int64)
        for j, vertices in enumerate(adaptive.vertex_sets):
            arrays[f"adaptive_vertices_{j}"] = np.asarray(vertices)
    if result.vertex_x0_deltas is not None:  # an initial-state box: each vertex row's start error δ
        arrays["vertex_x0_deltas"] = np.asarray(result.vertex_x0_deltas)
    if result.multipliers is not None:  # the augmented Lagrangian's state, so a loaded result warm-starts fully
        arrays["penalty"] = np.asarray(result.penalty)
        arrays["multiplier_count"] = np.asarray(len(result.multipliers))
        for i, lam in enumerate(result.multipliers):
            arrays[f"multiplier_{i}"] = np.asarray(lam)
    return {prefix + k: v for k, v in arrays.items()}


@dataclass
class ContactForceRecord:
    """The contact forces of a plan's animated rollouts (:mod:`rh_ddp.contact_forces`): ``frames`` the contact
    frames in their stored order, ``cases`` the disturbances d (cases, nd) of the rollouts, and ``forces``
    {result name: (cases, n, frames, 3)} float64, world axes, zero where a frame is not in contact."""

    frames: list[str]
    cases: np.ndarray
    forces: dict[str, np.ndarray]


#: The member holding a result's contact forces (under the result's prefix), and its metadata entry.
CONTACT_FORCES = "contact_forces"


def save_results(path, results: dict[str, SolveResult], metadata: dict | None = None, force: bool = False,
                 primary: str | None = None, outputs=None, contact_forces: ContactForceRecord | None = None) -> Path:
    """Write several results to one .npz, atomically: ``primary``'s (default: the last) under the plain names that
    :func:`load_result` reads, every other one under the prefix ``"<name>."`` (dashes as underscores).

    ``contact_forces``: stored as one member ``<prefix>contact_forces`` per result and, in the metadata, the entry
    ``"contact_forces": {"frames": [...], "cases": [[d...], ...]}`` (read back by :func:`load_contact_forces`).
    ``outputs``: a :class:`rh_ddp.outputs.StagedOutputs` to stage the file in, published with the run's other
    files; without it the file is published at once."""
    names = list(results)
    primary = names[-1] if primary is None else primary
    arrays = {}
    for name, result in results.items():
        arrays.update(result_arrays(result, "" if name == primary else _prefix(name)))
    metadata = dict(metadata or {})
    if contact_forces is not None:
        if set(contact_forces.forces) != set(results):
            raise ValueError(f"contact forces are given for {sorted(contact_forces.forces)}, the results are "
                             f"{sorted(results)}.")
        metadata[CONTACT_FORCES] = {"frames": list(contact_forces.frames),
                                    "cases": np.asarray(contact_forces.cases, dtype=float).tolist()}
        for name, forces in contact_forces.forces.items():
            arrays[("" if name == primary else _prefix(name)) + CONTACT_FORCES] = np.asarray(forces, dtype=np.float64)
    arrays["metadata_json"] = np.asarray(json.dumps(metadata, sort_keys=True))
    arrays["format_version"] = np.asarray(FORMAT_VERSION)
    arrays["result_names_json"] = np.asarray(json.dumps({"primary": primary, "names": names}))
    if outputs is not None:
        return outputs.add(path, lambda f: np.savez(f, **arrays), force=force, what="result file")
    return write_atomically(Path(path), lambda f: np.savez(f, **arrays), force=force)


def save_result(path, result: SolveResult, metadata: dict | None = None, force: bool = False) -> Path:
    """Write ``result`` (and JSON-serialisable ``metadata``) to ``path`` (.npz), atomically."""
    return save_results(path, {"result": result}, metadata, force)


def _prefix(name: str) -> str:
    return name.replace("-", "_") + "."


# -- reading: nothing in the file is trusted ------------------------------------------------------------------------
# What each stored member holds: its dtype (by kind) and rank, the layout result_arrays writes.
_FLOAT, _INT, _BOOL, _STR = "float64", "integer", "boolean", "unicode string"
_LAYOUT = {
    "xs": (_FLOAT, 2), "us": (_FLOAT, 2), "Ks": (_FLOAT, 3), "kappas": (_FLOAT, 2), "vertices": (_FLOAT, 2),
    "vertex_costs": (_FLOAT, 1), "vertex_xs": (_FLOAT, 3), "worst_cost": (_FLOAT, 0), "worst_vertex": (_INT, 0),
    "iterations": (_INT, 0), "solve_time_s": (_FLOAT, 0), "alpha": (_FLOAT, 0), "constraint_violation": (_FLOAT, 0),
    "status": (_STR, 0), "message": (_STR, 0), "penalty": (_FLOAT, 0), "multiplier_count": (_INT, 0),
    # multiplier_0, multiplier_1, ...: one λ vector a constraint, or one row a branch (the scenario tree's)
    "multiplier_": (_FLOAT, (1, 2)),
    **{"history_" + name: ({float: _FLOAT, int: _INT, bool: _BOOL}[dtype], 1)
       for name, dtype in _HISTORY_DTYPES.items()},
    "format_version": (_INT, 0), "metadata_json": (_STR, 0), "result_names_json": (_STR, 0),
    CONTACT_FORCES: (_FLOAT, 4),
    # the adaptive policy (rh_ddp.adaptive_policy): per leaf, and each uncertain reset's step and vertex set
    "adaptive_xs": (_FLOAT, 3), "adaptive_us": (_FLOAT, 3), "adaptive_Ks": (_FLOAT, 4),
    "adaptive_reset_steps": (_INT, 1), "adaptive_vertices_": (_FLOAT, 2),
    # an initial-state box (rh_ddp.initial_state_box): each vertex row's start error δ, (v, ndx)
    "vertex_x0_deltas": (_FLOAT, 2),
}
# Costs a failed solve may hold as +Inf (its rollout diverged); every other stored number is finite, and no stored
# number is NaN. The history is only reported, never computed with: it may hold ±Inf but not NaN.
_INFINITE_IF_FAILED = ("worst_cost", "vertex_costs", "constraint_violation")
# Deflate expands at most about 1032:1, so a deflated member claiming more than that is lying about its size.
_DEFLATE_MAX_RATIO = 1032
# What a damaged archive or member makes zipfile and zlib raise (a bad CRC, a short read, a broken directory), and
# what a damaged .npy header makes numpy.lib.format raise while it is parsed.
_ZIP_DAMAGE = (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, RuntimeError, NotImplementedError,
               struct.error, zlib.error)
_NPY_DAMAGE = (ValueError, TypeError, SyntaxError, RecursionError, OverflowError)
_NPY_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def _short(exc: BaseException) -> str:
    """An exception's text on one short line (numpy quotes whole headers in its messages)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 120 else text[:117] + "..."


def _bytes(n: int) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n} bytes" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024


def _memory_bytes() -> int | None:
    """This machine's physical memory, the bound on any one member (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def _dtype_is(dtype: np.dtype, kind: str) -> bool:
    if dtype.names is not None or dtype.subdtype is not None:
        return False
    if kind == _FLOAT:
        return dtype.kind == "f" and dtype.itemsize == 8
    if kind == _INT:
        return dtype.kind in "iu" and dtype.itemsize <= 8
    return dtype.kind == {_BOOL: "b", _STR: "U"}[kind]


class _Members:
    """The arrays of one result, each checked (presence, dtype, rank) as it is taken; here already in memory."""

    def __init__(self, path, arrays):
        self.path, self.arrays = path, arrays

    def error(self, name: str, text: str) -> ResultFileError:
        return ResultFileError(f"{self.path}: member {name} {text}")

    def missing(self, name: str) -> ResultFileError:
        return ResultFileError(f"{self.path} is not a complete rh-ddp result file: member {name} is missing.")

    def has(self, name: str) -> bool:
        return name in self.arrays

    def get(self, name: str, kind: str, ndim: int) -> np.ndarray:
        if name not in self.arrays:
            raise self.missing(name)
        array = np.asarray(self.arrays[name])
        self.check_header(name, array.dtype, array.shape, kind, ndim)
        return array

    def check_header(self, name: str, dtype: np.dtype, shape: tuple, kind: str, ndim: int) -> None:
        if not _dtype_is(dtype, kind):
            raise self.error(name, f"has dtype {dtype}; a result file stores it as {kind}s.")
        ranks = ndim if isinstance(ndim, tuple) else (ndim,)
        if len(shape) not in ranks:
            rank = " or ".join(f"{r}-d" for r in ranks)
            raise self.error(name, f"is a {len(shape)}-d array of shape {tuple(shape)}; a result file stores it as a "
                                   f"{rank} array{' (a scalar)' if ranks == (0,) else ''}.")


class _ArchiveMembers(_Members):
    """The members of an open ``.npz`` archive, each checked from its ``.npy`` header before it is allocated: the
    declared dtype and rank, and a declared size equal to what the member holds and within memory."""

    def __init__(self, path: Path, archive: zipfile.ZipFile, file_size: int):
        super().__init__(path, None)
        self.archive, self.file_size = archive, file_size
        self.infos = {info.filename: info for info in archive.infolist()}  # np.savez names a member "<name>.npy"

    def has(self, name: str) -> bool:
        return name + ".npy" in self.infos

    def get(self, name: str, kind: str, ndim: int) -> np.ndarray:
        if not self.has(name):
            raise self.missing(name)
        info = self.infos[name + ".npy"]
        self._check_sizes(name, info)
        try:
            with self.archive.open(info) as fp:
                version = np.lib.format.read_magic(fp)
                if version not in _NPY_HEADER_READERS:
                    raise self.error(name, f"is in .npy format version {version[0]}.{version[1]}; result files use "
                                           f"1.0 or 2.0.")
                shape, _, dtype = _NPY_HEADER_READERS[version](fp)
                header_size = fp.tell()
        except ResultFileError:
            raise
        except _ZIP_DAMAGE as exc:
            raise self.error(name, f"is damaged ({_short(exc)}).") from None
        except _NPY_DAMAGE as exc:
            raise self.error(name, f"has no valid .npy header ({_short(exc)}).") from None
        if any(dim < 0 for dim in shape):
            raise self.error(name, f"has no valid .npy header (the shape {shape} has a negative dimension).")
        self.check_header(name, dtype, shape, kind, ndim)
        declared, held = math.prod(shape) * dtype.itemsize, info.file_size - header_size
        if declared != held:
            raise self.error(name, f"declares shape {shape} of {dtype} ({_bytes(declared)}) but holds "
                                   f"{_bytes(max(held, 0))} of data.")
        try:
            with self.archive.open(info) as fp:
                array = np.lib.format.read_array(fp, allow_pickle=False)
        except _ZIP_DAMAGE + _NPY_DAMAGE as exc:
            raise self.error(name, f"is damaged ({_short(exc)}).") from None
        return array.astype(array.dtype.newbyteorder("="), copy=False)  # native byte order (numba, bit-exact)

    def _check_sizes(self, name: str, info: zipfile.ZipInfo) -> None:
        """The sizes the zip directory claims, before reading: a stored member holds what it claims in the file, a
        deflated one expands at most as deflate can, and none is larger than this machine's memory."""
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise self.error(name, f"is compressed with zip method {info.compress_type}; result files are stored "
                                   f"or deflated (numpy.savez, numpy.savez_compressed).")
        if info.compress_size > self.file_size or (
                info.file_size != info.compress_size if info.compress_type == zipfile.ZIP_STORED
                else info.file_size > _DEFLATE_MAX_RATIO * max(info.compress_size, 1)):
            raise self.error(name, f"claims {_bytes(info.file_size)} from {_bytes(info.compress_size)} of the "
                                   f"file's {_bytes(self.file_size)}, more than the file can hold (damaged).")
        memory = _memory_bytes()
        if memory is not None and info.file_size > memory:
            raise self.error(name, f"claims {_bytes(info.file_size)}, more than this machine's memory "
                                   f"({_bytes(memory)}).")


@contextlib.contextmanager
def _result_file(path: Path):
    """The checked members of the result file ``path``, once it is known to be an archive of a format version this
    rh-ddp reads."""
    if not path.exists():
        raise ResultFileError(f"result file {path} does not exist.")
    if not path.is_file():
        raise ResultFileError(f"result file {path} is not a file.")
    try:
        fp = open(path, "rb")
    except OSError as exc:
        raise ResultFileError(f"result file {path} cannot be read ({exc.strerror or _short(exc)}).") from None
    with fp:
        try:
            archive = zipfile.ZipFile(fp)
        except _ZIP_DAMAGE + _NPY_DAMAGE:
            raise ResultFileError(f"{path} is not an rh-ddp result file (not a zip archive / truncated).") from None
        with archive:
            members = _ArchiveMembers(path, archive, os.fstat(fp.fileno()).st_size)
            if not members.has("format_version"):
                raise ResultFileError(f"{path} is not an rh-ddp result file (it has no member format_version; this "
                                      f"rh-ddp reads format version {FORMAT_VERSION}).")
            version = int(members.get("format_version", *_LAYOUT["format_version"]))
            if version != FORMAT_VERSION:
                raise ResultFileError(
                    f"{path}: member format_version is {version}, but this rh-ddp reads result files of format "
                    f"version {FORMAT_VERSION}" + (" (the file was written by a newer rh-ddp: upgrade rh-ddp to read "
                                                   "it)." if version > FORMAT_VERSION else "."))
            yield members


#: The member kinds :func:`result_members`'s ``get(name, kind, ndim)`` checks a member against.
FLOAT, INT, STR = _FLOAT, _INT, _STR


@contextlib.contextmanager
def result_members(path):
    """The members of the result file ``path``, for the loaders of other kinds of result file
    (:mod:`rh_ddp.events.result_file`): the archive and its format version checked as :func:`load_results` checks
    them, and ``get(name, kind, ndim)`` reading one member checked from its ``.npy`` header (kind :data:`FLOAT`,
    :data:`INT` or :data:`STR`) before it is allocated; :class:`ResultFileError` with one sentence otherwise."""
    with _result_file(Path(path)) as members:
        yield members


def _json_object(members: _Members, name: str) -> dict:
    text = str(members.get(name, *_LAYOUT[name]))
    try:
        value = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise members.error(name, f"is not valid JSON ({_short(exc)}).") from None
    if not isinstance(value, dict):
        raise members.error(name, f"holds a JSON {type(value).__name__} where a JSON object is expected.")
    return value


def _refuse_another_kind(members: _Members) -> None:
    """One sentence for a result file of another kind (an event-triggered plan's: :mod:`rh_ddp.events.result_file`)
    where a solve's result is expected: a file with neither a solve's trajectory (``xs``) nor the names of its
    results, whose metadata names its ``kind``. (A solve's file with one of them missing is a damaged one, named by
    the member.)"""
    if members.has("xs") or members.has("result_names_json") or not members.has("metadata_json"):
        return
    kind = _json_object(members, "metadata_json").get("kind")
    if isinstance(kind, str):
        raise ResultFileError(f"{members.path} holds a result of another kind ({kind!r}), without the members xs "
                              f"and result_names_json of a solve's result that this command reads.")


def _result_names(members: _Members) -> tuple[str, list[str]]:
    """(primary, names) from result_names_json: names a non-empty list of distinct strings, primary one of them."""
    value = _json_object(members, "result_names_json")
    primary, names = value.get("primary"), value.get("names")
    if not (isinstance(names, list) and names and all(isinstance(name, str) for name in names)):
        raise members.error("result_names_json", "has no \"names\" holding a non-empty list of strings.")
    if len({_prefix(name) for name in names}) != len(names):
        raise members.error("result_names_json", f"names results whose members would share names: {names}.")
    if primary not in names:
        raise members.error("result_names_json", f"has a \"primary\" ({primary!r}) that is not one of its names.")
    return primary, names


def _read_result(members: _Members, prefix: str) -> SolveResult:
    """The result stored under ``prefix``: every member checked, then its shape against the others and its
    values against the rules above."""
    def get(key: str, layout: str = "") -> np.ndarray:
        array = members.get(prefix + key, *_LAYOUT[layout or key])
        if array.dtype.kind == "f":
            if key in _INFINITE_IF_FAILED and status is SolverStatus.FAILED:
                bad, what, rule = (np.isnan(array) | np.isneginf(array), "NaN or -Inf",
                                   "numbers or +Inf (a failed solve)")
            elif key == "alpha":  # +Inf: the epigraph form's (scenario_tree), the α → ∞ limit, has no α
                bad, what, rule = np.isnan(array) | np.isneginf(array), "NaN or -Inf", "numbers or +Inf (alpha)"
            elif key.startswith("history_"):
                bad, what, rule = np.isnan(array), "NaN", "numbers (±Inf at most)"
            else:
                bad, what, rule = ~np.isfinite(array), "NaN or Inf", "finite numbers"
            if bad.any():
                raise members.error(prefix + key, f"holds {what} ({np.count_nonzero(bad)} of {array.size} numbers), "
                                                  f"where a result file stores {rule}.")
        return array

    def expect(key: str, array: np.ndarray, shape: tuple, layout: str, known: str) -> None:
        if len(array.shape) != len(shape) or any(s is not None and a != s for a, s in zip(array.shape, shape)):
            raise members.error(prefix + key, f"has shape {array.shape}, not {layout} with {known}.")

    status = None  # read first: it decides whether costs may be infinite
    status_text = str(get("status"))
    try:
        status = SolverStatus(status_text)
    except ValueError:
        raise members.error(prefix + "status", f"is {status_text[:40]!r}, not one of "
                                               f"{', '.join(s.value for s in SolverStatus)}.") from None
    us = get("us")
    n, nu = us.shape
    from_us = f"n = {n}, nu = {nu} (from {prefix}us)"
    xs = get("xs")
    expect("xs", xs, (n + 1, None), "(n+1, nx)", from_us)
    nx = xs.shape[1]
    Ks = get("Ks")
    expect("Ks", Ks, (n, nu, None), "(n, nu, ndx)", from_us)
    kappas = get("kappas")
    expect("kappas", kappas, (n, nu), "(n, nu)", from_us)
    vertices = get("vertices")
    v = vertices.shape[0]
    if v == 0:
        raise members.error(prefix + "vertices", f"has shape {vertices.shape}: a result has at least one vertex.")
    vertex_costs = get("vertex_costs")
    expect("vertex_costs", vertex_costs, (v,), "(v,)", f"v = {v} (from {prefix}vertices)")
    vertex_xs = get("vertex_xs")
    expect("vertex_xs", vertex_xs, (v, n + 1, nx), "(v, n+1, nx)",
           f"v = {v}, n = {n}, nx = {nx} (from {prefix}vertices, {prefix}us and {prefix}xs)")
    worst_vertex = get("worst_vertex").item()
    if not 0 <= worst_vertex < v:
        raise members.error(prefix + "worst_vertex", f"is {worst_vertex}, not the index of one of the {v} vertices.")
    iterations = get("iterations").item()
    if iterations < 0:
        raise members.error(prefix + "iterations", f"is {iterations}; a count of iterations is not negative.")
    history_columns = {f.name: get("history_" + f.name) for f in fields(IterationInfo)}
    n_hist = len(history_columns["iteration"])
    for name, column in history_columns.items():
        expect("history_" + name, column, (n_hist,), "(iterations,)",
               f"{n_hist} iterations (from {prefix}history_iteration)")
    history = [IterationInfo(**{name: column[i].item() for name, column in history_columns.items()})
               for i in range(n_hist)]
    result = SolveResult(
        xs, us, Ks, kappas, worst_cost=float(get("worst_cost")), worst_vertex=int(worst_vertex), vertices=vertices,
        vertex_costs=vertex_costs, vertex_xs=vertex_xs, status=status, message=str(get("message")),
        iterations=int(iterations), history=history, solve_time_s=float(get("solve_time_s")),
        alpha=float(get("alpha")), constraint_violation=float(get("constraint_violation")))
    if members.has(prefix + "vertex_x0_deltas"):
        deltas = get("vertex_x0_deltas")
        expect("vertex_x0_deltas", deltas, (v, Ks.shape[2]), "(v, ndx)",
               f"v = {v}, ndx = {Ks.shape[2]} (from {prefix}vertices and {prefix}Ks)")
        result.vertex_x0_deltas = deltas
    if members.has(prefix + "multiplier_count"):
        count = get("multiplier_count").item()
        if count < 0:
            raise members.error(prefix + "multiplier_count", f"is {count}; a count of multipliers is not negative.")
        result.multipliers = [get(f"multiplier_{i}", "multiplier_") for i in range(count)]
        result.penalty = float(get("penalty"))
    if members.has(prefix + "adaptive_reset_steps") or any(members.has(prefix + name) for name in _ADAPTIVE_ARRAYS):
        result.adaptive_policy = _read_adaptive_policy(members, prefix, get, expect, n, nu, nx, Ks.shape[2])
        _check_adaptive_leaves(members, prefix, result.adaptive_policy, _leaf_rows(vertices, result.vertex_x0_deltas))
    return result


def _leaf_rows(vertices: np.ndarray, deltas: np.ndarray | None) -> np.ndarray:
    """The vertices of a result, one row a leaf: with an initial-state box each leaf is as many consecutive rows as
    there are starts, the first at δ = 0 (:class:`rh_ddp.solvers.epigraph.ScenarioTree`); that one is kept."""
    if deltas is None:
        return vertices
    own = np.all(deltas == 0.0, axis=1)
    copies = len(deltas) // max(1, int(np.count_nonzero(own)))
    return vertices[::max(1, copies)]


#: The members of an adaptive policy besides its reset steps and vertex sets: all of them or none.
_ADAPTIVE_ARRAYS = ("adaptive_xs", "adaptive_us", "adaptive_Ks", "adaptive_vertices_0")


def _check_adaptive_leaves(members: _Members, prefix: str, policy, vertices: np.ndarray) -> None:
    """The result's vertices are leaves of the adaptive policy: each one combination of the resets' vertex sets (the
    first reset's the slowest to vary), with as many components in all as the result's disturbances. The policy may
    hold more leaves than the result's vertices: a nominal weight (``SolverOptions.nominal_weight``) adds d = 0 to
    each uncertain reset's set, and the tree's leaves that mix it with the vertices, while the worst case and the
    result's vertices are the vertex combinations."""
    nd = sum(v.shape[1] for v in policy.vertex_sets)
    names = ", ".join(f"{prefix}adaptive_vertices_{j}" for j in range(len(policy.vertex_sets)))
    if nd != vertices.shape[1]:
        shapes = ", ".join(str(v.shape) for v in policy.vertex_sets)
        plural = "s" if len(policy.vertex_sets) > 1 else ""
        raise ResultFileError(f"{members.path}: the adaptive policy's member{plural} {names} (shape{plural} "
                              f"{shapes}) give disturbances of {nd} components in all, but member {prefix}vertices has shape "
                              f"{vertices.shape}: nd = {vertices.shape[1]}.")
    index = np.stack(np.meshgrid(*[np.arange(len(v)) for v in policy.vertex_sets], indexing="ij"),
                     axis=-1).reshape(-1, len(policy.vertex_sets))
    leaves = np.array([np.concatenate([v[i] for v, i in zip(policy.vertex_sets, row)]) for row in index])
    found = np.all(np.isclose(vertices[:, None, :], leaves[None, :, :], rtol=0, atol=1e-12), axis=2).any(axis=1)
    if not found.all():
        missing = vertices[int(np.flatnonzero(~found)[0])].tolist()
        raise members.error(prefix + "vertices", f"(shape {vertices.shape}) holds {missing}, which is none of the "
                                                 f"{len(leaves)} combinations of the adaptive policy's vertex sets "
                                                 f"({names}).")


def _read_adaptive_policy(members: _Members, prefix: str, get, expect, n: int, nu: int, nx: int, ndx: int):
    """The adaptive policy stored under ``prefix`` (:func:`result_arrays`), its arrays checked against the result's
    n, nu, nx, ndx and against its reset steps and vertex sets."""
    from .adaptive_policy import ImpactAdaptivePolicy

    if not members.has(prefix + "adaptive_reset_steps"):
        present = [prefix + name for name in _ADAPTIVE_ARRAYS if members.has(prefix + name)]
        raise members.error(prefix + "adaptive_reset_steps", f"is missing, while the adaptive policy's "
                                                             f"{', '.join(present)} are there: a damaged file.")
    steps = get("adaptive_reset_steps")
    R = steps.shape[0]
    if R == 0 or np.any(steps < 0) or np.any(steps >= n) or np.any(np.diff(steps) <= 0):
        raise members.error(prefix + "adaptive_reset_steps", f"is {steps.tolist()}, not increasing steps in "
                                                             f"[0, {n}) of at least one disturbed reset.")
    vertex_sets = [get(f"adaptive_vertices_{j}", "adaptive_vertices_") for j in range(R)]
    if members.has(prefix + f"adaptive_vertices_{R}"):
        raise members.error(prefix + f"adaptive_vertices_{R}", f"is there, but {prefix}adaptive_reset_steps has only "
                                                               f"{R} disturbed reset{'s' if R > 1 else ''}: a damaged "
                                                               f"file.")
    for j, vertices in enumerate(vertex_sets):
        if vertices.shape[0] < 1:
            raise members.error(prefix + f"adaptive_vertices_{j}", f"has shape {vertices.shape}: a disturbed reset "
                                                                   f"has at least one vertex.")
    L = math.prod(v.shape[0] for v in vertex_sets)
    known = f"{L} leaves (from {prefix}adaptive_vertices_*), n = {n}, nu = {nu}, nx = {nx}, ndx = {ndx}"
    xs, us, Ks = get("adaptive_xs"), get("adaptive_us"), get("adaptive_Ks")
    expect("adaptive_xs", xs, (L, n + 1, nx), "(L, n+1, nx)", known)
    expect("adaptive_us", us, (L, n, nu), "(L, n, nu)", known)
    expect("adaptive_Ks", Ks, (L, n, nu, ndx), "(L, n, nu, ndx)", known)
    return ImpactAdaptivePolicy(xs, us, Ks, steps.tolist(), vertex_sets)


def check_matches_problem(path, name: str, prefix: str, result: SolveResult, problem) -> None:
    """:class:`ResultFileError` (naming the file and the member) unless the result stored under ``prefix`` fits the
    problem built now from the file's stored config: the trajectory's and the gains' shapes, the disturbances (the
    problem's scenario vertices for a robust result, d = 0 for a nominal one) and an adaptive policy's reset steps
    and vertex sets (each the config's, with any point inside its box that the plan added). The file's members are
    consistent with each other already (the loaders check that)."""
    def error(member: str, text: str, what: str = "result") -> ResultFileError:
        return ResultFileError(f"{path}: member {prefix}{member} of the {name} {what} {text}")

    n = problem.horizon
    needs = {"xs": ((n + 1, problem.nx), "(n+1, nx)"), "us": ((n, problem.nu), "(n, nu)"),
             "Ks": ((n, problem.nu, problem.ndx), "(n, nu, ndx)")}
    for member, (shape, layout) in needs.items():
        if getattr(result, member).shape != shape:
            raise error(member, f"has shape {getattr(result, member).shape}, but the problem its stored config builds "
                                f"now needs {layout} = {shape}.", what="policy")
    vertices = result.vertices
    if vertices.shape[1] != problem.nd:
        raise error("vertices", f"has disturbances of dimension {vertices.shape[1]}, but the problem its stored "
                                f"config builds now has nd = {problem.nd}.")
    box = problem.x0_box
    deltas = result.vertex_x0_deltas
    if (deltas is None) != (box is None or len(vertices) == 1):
        raise error("vertex_x0_deltas", ("is missing, but the stored config declares an initial-state box" if deltas is None
                                         else "is stored, but the stored config declares no initial-state box") + ".")
    if deltas is not None:
        outside = [i for i, delta in enumerate(deltas) if not box.contains(delta, tol=1e-12)]
        if outside:
            raise error("vertex_x0_deltas", f"row {outside[0]} lies outside the stored config's initial-state box.")
        vertices = _leaf_rows(vertices, deltas)
    expected = problem.scenario_vertices() if len(vertices) > 1 else np.zeros((1, problem.nd))
    if vertices.shape != expected.shape or not np.allclose(vertices, expected, rtol=0, atol=1e-12):
        box = ", ".join(f"[{lo:+.6g}, {hi:+.6g}]" for lo, hi in zip(expected.min(axis=0), expected.max(axis=0)))
        raise error("vertices", f"holds {len(vertices)} disturbances that are not the {len(expected)} "
                                f"{'vertices of the disturbance box' if len(vertices) > 1 else 'nominal d = 0 of'} "
                                f"the stored config ({box}): the config and the arrays do not belong together.")
    adaptive = result.adaptive_policy
    if adaptive is None:
        return
    resets = problem.disturbed_resets
    steps = [seg.lo for seg in resets]
    if list(adaptive.reset_steps) != steps:
        raise error("adaptive_reset_steps", f"is {list(adaptive.reset_steps)}, but the stored config's disturbed "
                                            f"resets are at the steps {steps}.")
    for j, (stored, seg) in enumerate(zip(adaptive.vertex_sets, resets)):
        # the config's vertices, and inside their box any point the plan added (a refinement's scenario, the
        # nominal leaf of a nominal weight or tie-break)
        own = seg.node.disturbances.vertices
        same = stored.shape[1] == own.shape[1]
        held = same and bool(np.all(np.isclose(own[:, None, :], stored[None], rtol=0, atol=1e-12).all(axis=2)
                                    .any(axis=1)))
        inside = same and bool(np.all((stored >= own.min(axis=0) - 1e-12) & (stored <= own.max(axis=0) + 1e-12)))
        if not (held and inside):
            raise error(f"adaptive_vertices_{j}", f"(shape {stored.shape}) does not hold the vertex set "
                                                  f"{own.shape} of disturbed reset {j} of the stored config, with "
                                                  f"only points inside its box beside it.")


def load_result(path) -> tuple[SolveResult, dict]:
    """Read a file written by :func:`save_result` (or the primary result of :func:`save_results`): the result, and
    its metadata dict. A damaged file raises :class:`ResultFileError` naming the member."""
    with _result_file(Path(path)) as members:
        _refuse_another_kind(members)
        return _read_result(members, ""), _json_object(members, "metadata_json")


def load_results(path) -> tuple[dict[str, SolveResult], dict]:
    """Read every result of a file written by :func:`save_results`: ({name: result}, metadata). A damaged file
    raises :class:`ResultFileError` naming the member."""
    with _result_file(Path(path)) as members:
        _refuse_another_kind(members)
        primary, names = _result_names(members)
        results = {name: _read_result(members, "" if name == primary else _prefix(name)) for name in names}
        return results, _json_object(members, "metadata_json")


def result_from_arrays(content: dict[str, np.ndarray], path="<arrays>", prefix: str = "") -> SolveResult:
    """The :class:`SolveResult` stored under ``prefix`` in ``content`` (the arrays of :func:`result_arrays`),
    checked as a file's members are (dtype, shape, values); ResultFileError naming the member if one is wrong."""
    return _read_result(_Members(path, content), prefix)


def load_contact_forces(path) -> ContactForceRecord | None:
    """The contact forces stored by :func:`save_results` (``contact_forces``), or None if the file holds none (a
    robot without contacts, a file from an rh-ddp that did not store them).

    Trusts nothing: the metadata entry names distinct frames and finite cases of one dimension (that of the
    primary result's vertices), and each result's member is a finite float64 array (cases, n, frames, 3) with n
    that result's horizon (its ``us``); a member without the entry, or the entry without a member, is damage too.
    A damaged file raises :class:`ResultFileError` naming the member."""
    path = Path(path)
    with _result_file(path) as members:
        primary, names = _result_names(members)
        metadata = _json_object(members, "metadata_json")
        prefixes = {name: "" if name == primary else _prefix(name) for name in names}
        stored = [p + CONTACT_FORCES for p in prefixes.values() if members.has(p + CONTACT_FORCES)]
        entry = metadata.get(CONTACT_FORCES)
        if entry is None:
            if stored:
                raise members.error("metadata_json", f"has no \"{CONTACT_FORCES}\" entry naming the frames and "
                                                     f"cases of member {stored[0]}.")
            return None
        where = f'"{CONTACT_FORCES}" entry'
        if not isinstance(entry, dict):
            raise members.error("metadata_json", f"has a {where} that is a JSON {type(entry).__name__}, not an "
                                                 f"object with frames and cases.")
        frames, cases = entry.get("frames"), entry.get("cases")
        if not (isinstance(frames, list) and frames and all(isinstance(f, str) and f for f in frames)
                and len(set(frames)) == len(frames)):
            raise members.error("metadata_json", f"has a {where} whose frames are not a non-empty list of distinct "
                                                 f"frame names.")
        nd = members.get("vertices", *_LAYOUT["vertices"]).shape[1]
        if not (isinstance(cases, list) and cases and all(
                isinstance(d, list) and len(d) == nd and all(
                    isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in d)
                for d in cases)):
            raise members.error("metadata_json", f"has a {where} whose cases are not a non-empty list of finite "
                                                 f"disturbances of dimension nd = {nd} (from member vertices).")
        forces = {}
        for name, prefix in prefixes.items():
            member = prefix + CONTACT_FORCES
            array = members.get(member, *_LAYOUT[CONTACT_FORCES])
            n = members.get(prefix + "us", *_LAYOUT["us"]).shape[0]
            want = (len(cases), n, len(frames), 3)
            if array.shape != want:
                raise members.error(member, f"has shape {array.shape}, not (cases, n, frames, 3) = {want} with "
                                            f"{len(cases)} cases and {len(frames)} frames (from member "
                                            f"metadata_json) and n = {n} (from member {prefix}us).")
            bad = ~np.isfinite(array)
            if bad.any():
                raise members.error(member, f"holds NaN or Inf ({np.count_nonzero(bad)} of {array.size} numbers), "
                                            f"where a result file stores finite numbers.")
            forces[name] = array
        return ContactForceRecord(list(frames), np.array(cases, dtype=float).reshape(len(cases), nd), forces)
