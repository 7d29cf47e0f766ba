"""Saving and loading solve results as numpy ``.npz`` files: no pickles, atomic writes, bit-exact round trips.

A result file holds every array of a :class:`rh_ddp.SolveResult` (``xs``, ``us``, ``Ks``, ``kappas``, the
vertices, every vertex's cost and trajectory), the iteration history as one array per field, the status, and a
JSON string of metadata (for example the config that reproduces the solve). Strings are stored as numpy unicode
arrays, so :func:`load_result` reads with ``allow_pickle=False``. :func:`save_results` / :func:`load_results` keep
several results in one file (``rh-ddp plan`` stores HS-DDP's beside RH-DDP's), each under its own name prefix, and
a result's augmented-Lagrangian multipliers travel with it.

Writes go to a temporary file in the destination folder, which is flushed, synced and then renamed over the
destination (``os.replace`` is atomic on POSIX): an interrupted run never leaves half a file. An existing file is
not overwritten unless ``force=True``.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import fields
from pathlib import Path

import numpy as np

from .errors import RhDdpError
from .solver import IterationInfo, SolveResult, SolverStatus

FORMAT_VERSION = 1
_ARRAYS = ("xs", "us", "Ks", "kappas", "vertices", "vertex_costs", "vertex_xs")
_SCALARS = ("worst_cost", "worst_vertex", "iterations", "solve_time_s", "alpha", "constraint_violation")


class ResultFileError(RhDdpError):
    """A result file cannot be written (it exists, the folder is missing) or read (missing, not a result file)."""


def write_atomically(path: Path, write, force: bool = False, suffix: str = "") -> Path:
    """Call ``write(file_object)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    if path.exists() and not force:
        raise ResultFileError(f"{path} already exists; pass --force (force=True) to overwrite it.")
    if not path.parent.is_dir():
        raise ResultFileError(f"the folder {path.parent} does not exist.")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix + ".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp creates the file 0600; give it the mode a plain open() would (0666 less the umask)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def result_arrays(result: SolveResult, prefix: str = "") -> dict[str, np.ndarray]:
    """The named arrays that store ``result`` (every name prefixed by ``prefix``, so a file can hold several)."""
    arrays = {name: np.asarray(getattr(result, name)) for name in _ARRAYS}
    arrays.update({name: np.asarray(getattr(result, name)) for name in _SCALARS})
    arrays["status"] = np.asarray(result.status.value)
    arrays["message"] = np.asarray(result.message)
    for f in fields(IterationInfo):
        arrays["history_" + f.name] = np.asarray([getattr(h, f.name) for h in result.history],
                                                 dtype=bool if f.name == "accepted" else
                                                 int if f.name in ("iteration", "worst_vertex") else float)
    if result.multipliers is not None:  # the augmented Lagrangian's state, so a loaded result warm-starts fully
        arrays["penalty"] = np.asarray(result.penalty)
        arrays["multiplier_count"] = np.asarray(len(result.multipliers))
        for i, lam in enumerate(result.multipliers):
            arrays[f"multiplier_{i}"] = np.asarray(lam)
    return {prefix + k: v for k, v in arrays.items()}


def save_results(path, results: dict[str, SolveResult], metadata: dict | None = None, force: bool = False,
                 primary: str | None = None) -> Path:
    """Write several results to one .npz, atomically: ``primary``'s (default: the last) under the plain names that
    :func:`load_result` reads, every other one under the prefix ``"<name>."`` (dashes as underscores)."""
    names = list(results)
    primary = names[-1] if primary is None else primary
    arrays = {}
    for name, result in results.items():
        arrays.update(result_arrays(result, "" if name == primary else _prefix(name)))
    arrays["metadata_json"] = np.asarray(json.dumps(metadata or {}, sort_keys=True))
    arrays["format_version"] = np.asarray(FORMAT_VERSION)
    arrays["result_names_json"] = np.asarray(json.dumps({"primary": primary, "names": names}))
    return write_atomically(Path(path), lambda f: np.savez(f, **arrays), force=force)


def save_result(path, result: SolveResult, metadata: dict | None = None, force: bool = False) -> Path:
    """Write ``result`` (and JSON-serialisable ``metadata``) to ``path`` (.npz), atomically."""
    return save_results(path, {"result": result}, metadata, force)


def _prefix(name: str) -> str:
    return name.replace("-", "_") + "."


def _read(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise ResultFileError(f"result file {path} does not exist.")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise ResultFileError(f"{path} is not a readable .npz result file ({exc}).") from None


def load_result(path) -> tuple[SolveResult, dict]:
    """Read a file written by :func:`save_result` (or the primary result of :func:`save_results`): the result, and
    its metadata dict."""
    path = Path(path)
    content = _read(path)
    if "metadata_json" not in content:
        raise ResultFileError(f"{path} is not an rh-ddp result file (missing metadata_json).")
    return result_from_arrays(content, path), json.loads(str(content["metadata_json"]))


def load_results(path) -> tuple[dict[str, SolveResult], dict]:
    """Read every result of a file written by :func:`save_results`: ({name: result}, metadata)."""
    path = Path(path)
    content = _read(path)
    if "result_names_json" not in content or "metadata_json" not in content:
        raise ResultFileError(f"{path} is not an rh-ddp result file holding several results (no result_names_json).")
    names = json.loads(str(content["result_names_json"]))
    results = {name: result_from_arrays(content, path, "" if name == names["primary"] else _prefix(name))
               for name in names["names"]}
    return results, json.loads(str(content["metadata_json"]))


def result_from_arrays(content: dict[str, np.ndarray], path="<arrays>", prefix: str = "") -> SolveResult:
    """The :class:`SolveResult` stored under ``prefix`` in ``content`` (the arrays of :func:`result_arrays`)."""
    missing = [k for k in _ARRAYS + _SCALARS + ("status",) if prefix + k not in content]
    if missing:
        raise ResultFileError(f"{path} is not an rh-ddp result file (missing {', '.join(prefix + k for k in missing)}).")
    content = {k[len(prefix):]: v for k, v in content.items() if k.startswith(prefix)}
    n_hist = len(content.get("history_iteration", []))
    history = [IterationInfo(**{f.name: content["history_" + f.name][i].item() for f in fields(IterationInfo)})
               for i in range(n_hist)]
    result = SolveResult(
        **{name: content[name] for name in _ARRAYS},
        worst_cost=float(content["worst_cost"]), worst_vertex=int(content["worst_vertex"]),
        status=SolverStatus(str(content["status"])), message=str(content["message"]),
        iterations=int(content["iterations"]), history=history, solve_time_s=float(content["solve_time_s"]),
        alpha=float(content["alpha"]), constraint_violation=float(content["constraint_violation"]))
    if "multiplier_count" in content:
        result.multipliers = [content[f"multiplier_{i}"] for i in range(int(content["multiplier_count"]))]
        result.penalty = float(content["penalty"])
    return result
