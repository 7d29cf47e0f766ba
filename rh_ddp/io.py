"""Saving and loading solve results as numpy ``.npz`` files: no pickles, atomic writes, bit-exact round trips.

A result file holds every array of a :class:`rh_ddp.SolveResult` (``xs``, ``us``, ``Ks``, ``kappas``, the
vertices, every vertex's cost and trajectory), the iteration history as one array per field, the status, and a
JSON string of metadata (for example the config that reproduces the solve). Strings are stored as numpy unicode
arrays, so :func:`load_result` reads with ``allow_pickle=False``.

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


def save_result(path, result: SolveResult, metadata: dict | None = None, force: bool = False) -> Path:
    """Write ``result`` (and JSON-serialisable ``metadata``) to ``path`` (.npz), atomically."""
    arrays = {name: np.asarray(getattr(result, name)) for name in _ARRAYS}
    arrays.update({name: np.asarray(getattr(result, name)) for name in _SCALARS})
    arrays["status"] = np.asarray(result.status.value)
    arrays["message"] = np.asarray(result.message)
    for f in fields(IterationInfo):
        arrays["history_" + f.name] = np.asarray([getattr(h, f.name) for h in result.history],
                                                 dtype=bool if f.name == "accepted" else
                                                 int if f.name in ("iteration", "worst_vertex") else float)
    arrays["metadata_json"] = np.asarray(json.dumps(metadata or {}, sort_keys=True))
    arrays["format_version"] = np.asarray(FORMAT_VERSION)
    return write_atomically(Path(path), lambda f: np.savez(f, **arrays), force=force)


def load_result(path) -> tuple[SolveResult, dict]:
    """Read a file written by :func:`save_result`: the result, and its metadata dict."""
    path = Path(path)
    if not path.is_file():
        raise ResultFileError(f"result file {path} does not exist.")
    try:
        with np.load(path, allow_pickle=False) as data:
            content = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise ResultFileError(f"{path} is not a readable .npz result file ({exc}).") from None
    missing = [k for k in _ARRAYS + _SCALARS + ("status", "metadata_json") if k not in content]
    if missing:
        raise ResultFileError(f"{path} is not an rh-ddp result file (missing {', '.join(missing)}).")
    n_hist = len(content.get("history_iteration", []))
    history = [IterationInfo(**{f.name: content["history_" + f.name][i].item() for f in fields(IterationInfo)})
               for i in range(n_hist)]
    result = SolveResult(
        **{name: content[name] for name in _ARRAYS},
        worst_cost=float(content["worst_cost"]), worst_vertex=int(content["worst_vertex"]),
        status=SolverStatus(str(content["status"])), message=str(content["message"]),
        iterations=int(content["iterations"]), history=history, solve_time_s=float(content["solve_time_s"]),
        alpha=float(content["alpha"]), constraint_violation=float(content["constraint_violation"]))
    return result, json.loads(str(content["metadata_json"]))
