"""``rh-ddp batch``: many plans at once — every config × every value of a sweep — spread over the cores of this
machine or over a Dask cluster, each written as ``rh-ddp plan`` writes it, and one summary of them all.

Each task is exactly :func:`rh_ddp.plan.plan` for one config (with a sweep, the config with the sweep's value put
into its key: :mod:`rh_ddp.sweep`), writing ``DIR/<config name>.npz`` (with a sweep
``DIR/<config name>__<key>=<value>.npz``) atomically, under the one overwrite rule (:mod:`rh_ddp.outputs`). A task
runs where it is sent and writes its own file there, so on a cluster DIR must be a folder every worker can write
(a shared file system), as for any Dask job that writes files.

- **Locally** (the default) the tasks go to a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes (default: every core this process may use): nothing to start, and one task a core since each solve is
  single-threaded. ``workers = 1`` runs them one after the other in this process. The workers are started with
  ``spawn``, a clean interpreter each, so a batch behaves the same on every platform and no lock held by a thread
  of the parent (a progress bar's, a BLAS pool's) is copied into a child half-taken.
- **On a cluster**, ``scheduler = "tcp://host:port"`` sends them to a running Dask ``distributed`` scheduler
  (``pip install 'rh-ddp[cluster]'``). Dask rather than Ray: a plan is one Python function call on a few arrays
  from end to end, exactly a Dask future; ``distributed`` is a pure-Python package that installs with pip where
  rh-ddp does (Ray is a large native runtime with its own object store, dashboard and daemons, tied to particular
  platforms and Python versions); and its ``LocalCluster`` starts in a test, in seconds, the same scheduler
  protocol a real cluster speaks. Its schedulers also run under the batch systems labs already have
  (dask-jobqueue for Slurm or PBS, dask-kubernetes).

The results are the same bit for bit wherever a task runs: a plan is deterministic, and each task is planned alone
in its process (a test compares the arrays of a batch on a Dask ``LocalCluster`` with those of a serial one).

A task that fails — a config that does not build (a bad value, a missing URDF), a solver error — is reported in
the summary with its reason and the others go on. A task whose result file exists and reads is not planned again
("skipped (exists)", its numbers read from the file) unless ``force``, so a rerun after an interruption finishes what is
missing; one whose file exists but does not read (truncated, empty, a dangling symbolic link) is reported failed
with the file and the reason, and the file is kept. An interruption (Ctrl-C, SIGTERM) stops every worker the way
``rh-ddp plan`` stops: each removes its
temporary file, so DIR holds only complete result files.

With ``simulate`` (``rh-ddp batch --simulate``) each planned task is also replayed in MuJoCo where it ran, as
``rh-ddp simulate`` replays it (:mod:`rh_ddp.sim`), into ``DIR/<name>.sim.npz``, and its record holds each
method's MuJoCo falls, worst and nominal cost and sim-to-model gap (or why it could not be replayed).

The summary — for each task its status, each method's worst and nominal cost, the worst case against the lower
bound, the falls, the time — is returned (the JSON report), printed as one table (:func:`format_summary`) and
written as ``DIR/batch_summary.json``; with a sweep, ``DIR/tradeoff.png`` draws each method's worst against its
nominal cost over the sweep (:mod:`rh_ddp.viz.tradeoff_plot`). Those two are the batch's own files, replaced on
every run.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import json
import math
import multiprocessing
import os
import signal
import time
from pathlib import Path

from .config import read_config_text
from .errors import RhDdpError
from .outputs import StagedOutputs, check_distinct, check_folder, check_output, json_safe
from .progress import phase
from .sweep import Sweep, check_key

#: The summary and the trade-off figure a batch writes into its folder.
SUMMARY_FILE = "batch_summary.json"
TRADEOFF_FILE = "tradeoff.png"
PLANNED, FAILED, SKIPPED = "planned", "failed", "skipped (exists)"
#: A task planned and written whose plan is not converged (a solve failed, a limit broke, a rollout fell): the
#: reason gives each method's status.
NOT_CONVERGED = "not converged"
#: Seconds a scheduler has to answer before the batch gives up (before any work).
CONNECT_TIMEOUT = 10
METHODS = ("hs-ddp", "rh-ddp")


class BatchError(RhDdpError):
    """A batch that cannot start: bad workers, an unreachable scheduler, two tasks writing one file."""


@dataclasses.dataclass(frozen=True)
class Task:
    """One plan of a batch: a config, the sweep's key and value (None without a sweep), and its result file."""

    config: str
    out: str
    key: str | None = None
    value: object = None
    label: str | None = None  # the value as file names and tables show it
    simulate: bool = False    # also replay the plan in MuJoCo (rh_ddp.sim), writing simulation_out
    model_tolerance: float | None = None  # the simulation's (rh_ddp.sim.replay.simulate); None: its default

    @property
    def simulation_out(self) -> str:
        return str(Path(self.out).with_suffix(".sim.npz"))

    @property
    def name(self) -> str:
        return Path(self.out).stem


def make_tasks(configs, out_dir, sweep: Sweep | None = None, simulate: bool = False,
               model_tolerance: float | None = None) -> list[Task]:
    """Every config × every sweep value as a :class:`Task`, in that order; :class:`BatchError` if two of them
    would write the same file (two configs of one name in different folders)."""
    tasks = []
    for config in configs:
        stem = Path(config).stem
        if sweep is None:
            tasks.append(Task(str(config), str(Path(out_dir) / f"{stem}.npz"), simulate=simulate,
                              model_tolerance=model_tolerance))
            continue
        for value, label in zip(sweep.values, sweep.labels):
            tasks.append(Task(str(config), str(Path(out_dir) / f"{stem}__{sweep.key}={label}.npz"), sweep.key, value,
                              label, simulate, model_tolerance))
    seen = {}
    for task in tasks:
        if task.out in seen:
            raise BatchError(f"the configs {seen[task.out]} and {task.config} would both write {task.out}; give them "
                             f"different file names.")
        seen[task.out] = task.config
    return tasks


def check_inputs(configs, out_dir, sweep: Sweep | None = None, workers: int | None = None,
                 simulate: bool = False, model_tolerance: float | None = None) -> list[Task]:
    """Everything a batch needs, checked before any work: each config exists and is readable, the sweep's key is
    one of each config's, ``out_dir`` can hold the files, ``workers`` is a whole number >= 1. Returns the tasks."""
    if not configs:
        raise BatchError("give at least one config.")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise BatchError(f"workers must be a whole number >= 1, got {workers!r}.")
    if model_tolerance is not None:
        if not simulate:
            raise BatchError("--model-tolerance is the simulation's: give --simulate too.")
        from .sim.replay import check_model_tolerance

        check_model_tolerance(model_tolerance)
    for config in configs:
        text = read_config_text(config)  # a missing or unreadable config: one sentence, exit 2
        if sweep is not None:
            check_key(text, sweep.key, str(config))
    out = check_folder(out_dir, what="batch folder")
    tasks = make_tasks(configs, out, sweep, simulate, model_tolerance)
    if simulate:
        from .sim.replay import require_mujoco

        require_mujoco()  # which extra to install, before any work
    for own in (SUMMARY_FILE, TRADEOFF_FILE):
        check_output(out / own, force=True, what="batch summary", create_folder=True)
    check_distinct({f"the result file of {t.name}": Path(t.out) for t in tasks}
                   | {f"the simulation file of {t.name}": Path(t.simulation_out) for t in tasks if t.simulate}
                   | {"the summary": out / SUMMARY_FILE, "the trade-off figure": out / TRADEOFF_FILE})
    return tasks


# -- one task -------------------------------------------------------------------------------------------------------
def _record(task: Task, status: str, seconds: float | None, reason: str = "", report: dict | None = None) -> dict:
    record = {"task": task.name, "config": task.config, "out": task.out, "status": status, "time_s": seconds}
    if task.key is not None:
        record["sweep"] = {"key": task.key, "value": task.value}
    if reason:
        record["reason"] = reason
    if report is not None:
        record["methods"] = {m: _method_numbers(r) for m, r in report.get("results", {}).items()}
    return record


def _method_numbers(r: dict) -> dict:
    limits = r.get("limits") if isinstance(r.get("limits"), dict) else {}
    return {"status": r.get("status"), "worst_cost": r.get("worst_cost"), "nominal_cost": r.get("nominal_cost"),
            "bound_ratio": r.get("bound_ratio"), "falls": r.get("falls"),
            "limits": {k: v for k, v in limits.items() if k != "limits_in_force"}}


def run_task(task: Task, force: bool = False) -> dict:
    """Plan one task (what ``rh-ddp plan`` does for its config) and return its summary record; a failure is the
    record's ``reason``, not an exception (an interruption still propagates)."""
    from .plan import plan
    from .progress import showing
    from .sweep import swept_config

    t0 = time.perf_counter()
    try:
        with showing(None):  # a task's own phases are not shown: the batch's line counts the tasks
            config = None if task.key is None else swept_config(task.config, task.key, task.value)
            report = plan(task.config, task.out, force=force, config=config,
                          sweep=None if task.key is None else {"key": task.key, "value": task.value})
    except RhDdpError as exc:
        return _record(task, FAILED, time.perf_counter() - t0, str(exc))
    except Exception as exc:  # a solver error: the batch goes on, the summary says what it was
        return _record(task, FAILED, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}")
    status = PLANNED if report.get("converged", True) else NOT_CONVERGED
    reason = "" if status == PLANNED else "; ".join(f"{m}: {r['status']}" for m, r in report["results"].items()
                                                      if r["status"] != "converged")
    record = _record(task, status, time.perf_counter() - t0, reason, report=report)
    if task.simulate:
        record["simulation"] = _simulated(task, force)
    return record


def _simulated(task: Task, force: bool) -> dict:
    """``rh-ddp simulate`` on a task's result file (:mod:`rh_ddp.sim.replay`), writing its ``.sim.npz``: each
    method's falls, worst and nominal MuJoCo cost and largest sim-to-model gap, or the reason it could not run."""
    from .progress import showing
    from .sim.replay import simulate

    try:
        with showing(None):
            report, _ = simulate(task.out, out=task.simulation_out, force=force, model_tolerance=task.model_tolerance)
    except RhDdpError as exc:
        return {"reason": str(exc)}
    methods = report["offsets"][0]["methods"]
    return {"out": task.simulation_out,
            "methods": {m: {k: s[k] for k in ("falls", "runs", "worst_cost", "nominal_cost", "max_gap")}
                        for m, s in methods.items()}}


def _skipped(task: Task) -> dict:
    """The record of a task whose result file exists: skipped, its numbers read from the file, when the file reads
    as a plan's result; failed, with the reason naming the file, when it does not (truncated, empty, a dangling
    symbolic link, another file): such a task is not done, and its file is kept for the user to look at."""
    from .plan import load_plan_results

    path = Path(task.out)
    keep = "it was not planned again (remove it, or rerun with --force to replace it)"
    if path.is_symlink() and not path.exists():
        return _record(task, FAILED, None, f"its result file {path} is a symbolic link to {os.readlink(path)}, "
                                           f"which does not exist: {keep}.")
    try:
        _, metadata = load_plan_results(path)
    except RhDdpError as exc:
        return _record(task, FAILED, None, f"its result file {path} exists but does not read ({exc}); {keep}.")
    report = metadata.get("report") if isinstance(metadata.get("report"), dict) else {}
    return _record(task, SKIPPED, None, report=report)


class _Interrupted(BaseException):
    """SIGTERM (or SIGHUP) in a worker process: raised like KeyboardInterrupt so that the plan's cleanup runs."""


def _worker_start() -> None:
    """In each local worker process: a termination signal unwinds the task (its temporary file is removed), raised
    at a safe point (:mod:`rh_ddp.safe_signals`: never inside numba's compiler)."""
    from .safe_signals import DeferredRaise

    caught = [getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name)]

    def ignore_repeats():  # the first signal unwinds the task; a repeated one (the pool terminating its workers
        for signum in caught:  # again once one has exited) must not cut the cleanup that removes its files
            signal.signal(signum, signal.SIG_IGN)

    raise_interrupted = DeferredRaise(_Interrupted, ignore_repeats)
    for signum in caught:
        signal.signal(signum, raise_interrupted)


# -- the batch ------------------------------------------------------------------------------------------------------
def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_batch(configs, out_dir, sweep: Sweep | None = None, workers: int | None = None,
              scheduler: str | None = None, force: bool = False, simulate: bool = False,
              model_tolerance: float | None = None) -> dict:
    """Plan every config × sweep value (the module docstring); returns the JSON-ready summary. Bad input raises an
    :class:`~rh_ddp.errors.RhDdpError` with one sentence before anything is planned or written. ``simulate``:
    also replay each plan in MuJoCo (``rh-ddp simulate``, :mod:`rh_ddp.sim`) into ``<task>.sim.npz`` and add its
    numbers to the task's record (a task whose result file exists and is skipped is not simulated);
    ``model_tolerance``: that simulation's (:func:`rh_ddp.sim.replay.simulate`)."""
    tasks = check_inputs(configs, out_dir, sweep, workers, simulate, model_tolerance)
    client = _connect(scheduler) if scheduler is not None else None
    Path(out_dir).mkdir(parents=True, exist_ok=True)  # (check_inputs made sure it can be)
    t0 = time.perf_counter()
    records: dict[str, dict] = {}
    todo, lost = [], set()
    for task in tasks:
        if not force and os.path.lexists(task.out):
            records[task.out] = _skipped(task)
        else:
            todo.append(task)
    workers = workers or default_workers()
    try:
        with phase("batch", total=len(todo), unit="tasks") as shown:
            def done(record: dict) -> None:
                records[record["out"]] = record
                worst = [m["worst_cost"] for m in record.get("methods", {}).values()]
                shown.advance(note=f"{record['task']}: {record['status']}"
                              + (f" (worst {max(worst):.4g})" if worst and None not in worst else ""))

            if client is not None:
                lost = _run_on_dask(client, todo, force, done)
            elif workers == 1 or len(todo) <= 1:
                for task in todo:
                    done(run_task(task, force))
            else:
                run_on_processes(todo, force, min(workers, len(todo)), done)
    finally:
        if client is not None:
            _close(client)
    if client is not None:
        _reconcile(records, [t for t in todo if t.out in lost])
    summary = {
        "out": str(out_dir),
        "engine": ("dask " + scheduler) if client is not None else
                  ("serial" if workers == 1 or len(todo) <= 1 else f"{min(workers, len(todo))} local processes"),
        "sweep": None if sweep is None else {"key": sweep.key, "values": list(sweep.values)},
        "tasks": [records[t.out] for t in tasks],
        "counts": {status: sum(records[t.out]["status"] == status for t in tasks)
                   for status in (PLANNED, NOT_CONVERGED, FAILED, SKIPPED)},
        "total_time_s": time.perf_counter() - t0,
    }
    # every task planned and converged, or skipped: ``rh-ddp batch`` exits 3 otherwise (rh_ddp.cli)
    summary["converged"] = not any(records[t.out]["status"] in (NOT_CONVERGED, FAILED) for t in tasks)
    out = Path(out_dir)
    summary["summary"] = str(out / SUMMARY_FILE)
    from .demos.common import draw_each

    with StagedOutputs() as outputs:
        drawers = {}
        if sweep is not None:
            from .viz.tradeoff_plot import plot_tradeoff

            drawers["tradeoff"] = lambda: plot_tradeoff(_tradeoff_points(summary["tasks"]), out / TRADEOFF_FILE,
                                                        key=sweep.key, outputs=outputs)
        drawn, summary["figures_skipped"] = draw_each(drawers)
        if drawn:
            summary["tradeoff"] = str(drawn["tradeoff"])
        outputs.add(out / SUMMARY_FILE, lambda f: f.write(json.dumps(json_safe(summary), indent=1).encode() + b"\n"),
                    force=True, what="batch summary", create_folder=True)
    return summary


def _tradeoff_points(records: list[dict]) -> dict:
    """{config: {method: [(value label, nominal cost, worst cost), ...]}} of the tasks with finite numbers."""
    points: dict = {}
    for r in records:
        if "methods" not in r or "sweep" not in r:
            continue
        for method, m in r["methods"].items():
            worst, nominal = m.get("worst_cost"), m.get("nominal_cost")
            if isinstance(worst, float) and isinstance(nominal, float) and math.isfinite(worst) and \
                    math.isfinite(nominal):
                label = r["task"].rpartition("=")[2]
                points.setdefault(Path(r["config"]).stem, {}).setdefault(method, []).append((label, nominal, worst))
    return points


def run_on_processes(tasks: list[Task], force: bool, workers: int, done) -> None:
    """The tasks on a pool of local processes; an interruption stops every worker (each cleans up) before it
    propagates."""
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                                  initializer=_worker_start)
    futures = {pool.submit(run_task, task, force): task for task in tasks}
    try:
        for future in concurrent.futures.as_completed(futures):
            done(_outcome(future, futures[future]))
    except BaseException:
        for future in futures:
            future.cancel()
        # the running tasks unwind on SIGTERM (_worker_start) and remove their temporary files
        for process in list(getattr(pool, "_processes", {}).values()):
            if process.is_alive():
                process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _connect(address: str):
    """A Dask client of the scheduler at ``address``; :class:`BatchError` if distributed is missing or the
    scheduler does not answer as a Dask scheduler within :data:`CONNECT_TIMEOUT` (:func:`_check_scheduler`)."""
    try:
        from distributed import Client
    except ImportError:
        raise BatchError("--scheduler needs Dask's distributed: pip install 'rh-ddp[cluster]'.") from None
    if "://" not in address and not address.count(":") == 1:
        raise BatchError(f"--scheduler {address!r} is not a scheduler address such as tcp://host:8786.")
    _check_scheduler(address)
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise BatchError(f"cannot reach the Dask scheduler at {address} ({exc}).") from None
    try:  # a scheduler without workers would hold the tasks for ever: give an adaptive cluster the timeout to start one
        client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
    except (TimeoutError, OSError):
        _close(client)
        raise BatchError(f"the Dask scheduler at {address} has no workers to run the tasks (none joined within "
                         f"{CONNECT_TIMEOUT} s; start some with: dask worker {address}).") from None
    return client


def _check_scheduler(address: str) -> None:
    """:class:`BatchError` unless a Dask scheduler at ``address`` completes Dask's handshake and answers who it is
    within :data:`CONNECT_TIMEOUT` seconds in all. Dask's own connect timeout covers only the TCP connection, not
    the handshake after it: a port that accepts and never answers would hold the batch for ever, and a server of
    another protocol (HTTP) is read as Dask's frames (lengths of exabytes). This looks first, with one deadline
    over the connection, the handshake and an ``identity`` request, before any Client exists (whose finaliser
    would otherwise report its own failure later)."""
    from distributed.comm import connect, parse_host_port
    from distributed.comm.registry import backends

    scheme = address.partition("://")[0] if "://" in address else "tcp"
    if scheme not in backends:
        raise BatchError(f"--scheduler {address}: {scheme}:// is not a protocol Dask speaks (it speaks "
                         f"{', '.join(f'{b}://' for b in sorted(backends))}).")

    stage = ["connecting"]

    async def identity():
        if scheme in ("tcp", "tls", "ws", "wss"):  # first whether anything accepts there (Dask's connect would retry)
            _, writer = await asyncio.open_connection(*parse_host_port(address.partition("://")[2] or address))
            writer.close()
        stage[0] = "handshake"
        comm = await connect(address, timeout=CONNECT_TIMEOUT)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        answer = asyncio.run(asyncio.wait_for(identity(), CONNECT_TIMEOUT))
    except Exception as exc:  # noqa: BLE001 - refused, reset, timed out, another protocol's bytes misread, ...
        raise BatchError(_unreachable(address, stage[0], exc)) from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise BatchError(f"the server at {address} answered, but not as a Dask scheduler does.")


def _unreachable(address: str, stage: str, exc: BaseException) -> str:
    """The sentence for a scheduler check that failed at ``stage`` ("connecting" or "handshake")."""
    if stage == "connecting":
        why = f"{exc}".splitlines()[0][:200] if f"{exc}" else type(exc).__name__
        return f"cannot reach the Dask scheduler at {address} ({why})."
    if isinstance(exc, (TimeoutError, asyncio.TimeoutError)):
        return (f"the server at {address} accepted the connection but did not answer Dask's handshake within "
                f"{CONNECT_TIMEOUT} s: it is not a Dask scheduler, or not one that can serve.")
    return f"the server at {address} does not speak Dask's protocol ({type(exc).__name__} on its answer)."


def _run_on_dask(client, tasks: list[Task], force: bool, done) -> set[str]:
    """The tasks as Dask futures; an interruption cancels those not finished. Dask's own log lines are held back
    meanwhile (a lost scheduler is logged as tracebacks of its reconnection attempts): what happened to each task
    is its record's reason. Returns the result files of the tasks whose results the lost scheduler took along."""
    from distributed import as_completed

    futures = {client.submit(run_task, task, force, pure=False, key=f"rh-ddp-batch-{task.name}-{os.getpid()}-{i}"): task
               for i, task in enumerate(tasks)}
    lost = set()
    with _dask_logs_held():
        try:
            for future in as_completed(list(futures), loop=client.loop):
                task = futures[future]
                if future.cancelled():  # only the batch cancels, on an interruption: here the scheduler was lost
                    lost.add(task.out)
                    done(_record(task, FAILED, None, f"the connection to the Dask scheduler at "
                                                     f"{client.scheduler.address} was lost before its result came "
                                                     f"back (a worker may still finish it and write {task.out}; a "
                                                     f"rerun of the batch then reads that file)"))
                else:
                    done(_outcome(future, task))
        except BaseException:
            with contextlib.suppress(Exception):
                client.cancel(list(futures))
            raise
    return lost


@contextlib.contextmanager
def _dask_logs_held():
    """The ``distributed`` loggers at CRITICAL for the duration, then as they were."""
    import logging

    loggers = [logging.getLogger(name) for name in ("distributed", "distributed.client", "distributed.comm",
                                                    "distributed.batched", "distributed.utils")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _close(client) -> None:
    """Close the Dask client within :data:`CONNECT_TIMEOUT`, quietly when its scheduler is gone."""
    with _dask_logs_held(), contextlib.suppress(Exception):
        client.close(timeout=CONNECT_TIMEOUT)


def _outcome(future, task: Task) -> dict:
    """A finished future's record; a worker that died under its task (a crash in native code, killed for memory)
    fails that task, not the batch."""
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 - BrokenProcessPool, Dask's KilledWorker, ...
        why = " ".join(f"{exc}".split())
        return _record(task, FAILED, None, f"its worker stopped ({type(exc).__name__}: {why})")


def _reconcile(records: dict[str, dict], lost: list[Task]) -> None:
    """A task whose result the lost scheduler took along, but whose result file the worker that went on published
    meanwhile, is reported from that file: the summary says what the folder holds."""
    for task in lost:
        if os.path.isfile(task.out):
            read = _skipped(task)
            if "reason" not in read:
                read["status"] = PLANNED
                records[task.out] = read


# -- the table ------------------------------------------------------------------------------------------------------
#: The limit columns of the summary table: {limit field: title}.
LIMIT_COLUMNS = {"max_torque_ratio": "|u|/limit", "min_normal_force": "min f_n", "max_friction_ratio": "|f_t|/μf_n",
                 "max_joint_speed_ratio": "|v|/limit", "max_touchdown_speed": "touchdown"}


def format_summary(summary: dict) -> str:
    """The summary as the text ``rh-ddp batch`` prints: one row a task (with the worst value of each limit over
    its verification), the counts, the files."""
    from .demos.common import STATUS_WIDTH, cell, clip

    names = [n for n in LIMIT_COLUMNS if any(n in (m.get("limits") or {}) for r in summary["tasks"]
                                             for m in (r.get("methods") or {}).values())]
    rows = [("task", "status", "method", "worst", "nominal", "vs bound", "falls",
             *[LIMIT_COLUMNS[n] for n in names], "time [s]")]
    reasons = []
    for r in summary["tasks"]:
        time_text = "-" if r["time_s"] is None else cell(r["time_s"], ".1f")
        methods = r.get("methods") or {}
        status = clip(r["status"], STATUS_WIDTH)
        if not methods:
            rows.append((r["task"], status, "-", "-", "-", "-", "-", *["-"] * len(names), time_text))
        for i, (method, m) in enumerate(methods.items()):
            limits = m.get("limits") or {}
            rows.append((r["task"] if i == 0 else "", status if i == 0 else "", method, _number(m["worst_cost"]),
                         _number(m["nominal_cost"]), cell(m.get("bound_ratio"), ".4f"),
                         "-" if m.get("falls") is None else str(m["falls"]),
                         *[cell(limits.get(n), ".3f") for n in names], time_text if i == 0 else ""))
        if r.get("reason"):
            reasons.append(f"{r['task']}: {r['reason']}")
        if "simulation" in r:
            sim = r["simulation"]
            reasons.append(f"{r['task']}: MuJoCo: " + (sim["reason"] if "reason" in sim else "; ".join(
                f"{m} falls {s['falls']}/{s['runs']}, worst {_number(s['worst_cost'])}" for m, s in
                sim["methods"].items())))
    widths = [max(len(row[j]) for row in rows) for j in range(len(rows[0]))]
    lines = ["  ".join(text.ljust(w) if j < 3 else text.rjust(w) for j, (text, w) in enumerate(zip(row, widths)))
             .rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    c = summary["counts"]
    lines += ["", f"{len(summary['tasks'])} tasks on {summary['engine']}: {c[PLANNED]} planned, "
              f"{c.get(NOT_CONVERGED, 0)} planned but not converged, {c[FAILED]} failed, "
              f"{c[SKIPPED]} skipped (result file exists); {summary['total_time_s']:.1f} s"]
    lines += reasons
    lines.append(f"summary: {summary['summary']}")
    if "tradeoff" in summary:
        lines.append(f"trade-off figure: {summary['tradeoff']}")
    for name, why in summary.get("figures_skipped", {}).items():
        lines.append(f"{name} not drawn: {why}")
    return "\n".join(lines)


def _number(value) -> str:
    from .demos.common import cell

    return cell(value, ".4f")
