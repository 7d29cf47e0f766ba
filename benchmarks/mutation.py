"""``python -m benchmarks.mutation``: mutation testing of rh_ddp/ with Cosmic Ray, each mutant checked against the tests
that execute its line; a score table on stdout.

Not part of CI (pytest collects ``tests/`` only, and nothing imports this module). Needs the ``mutation`` extra:
``pip install -e ".[test,mutation]"``.

Which tests a mutant runs. The whole suite is run once under coverage.py with one dynamic context per test
(pytest-cov's ``--cov-context=test``), which gives, for every line of rh_ddp/, the tests that executed it; the map
is cached in ``--out`` under the hash of the source tree (rh_ddp/, tests/, examples/, robots/, urdf/, csrc/,
pyproject.toml), so it is recorded again only when one of those changes. A mutant runs the union of the tests that
executed the statement holding its mutated line, fastest first, ``-x`` so a killed mutant stops at its first failing
test (:meth:`TestMap.tests_for_line`), except that the tests which killed an earlier mutant of the same module go first,
the latest killer first (:func:`in_killer_order`: the same tests, so the same verdicts, in less time). The Python subprocesses a test starts (the CLI's tests run ``rh-ddp``
so) are measured too (coverage's ``[run] patch = subprocess``), their lines recorded under the test's own context
(``<nodeid>|sub-run``, or ``sub-setup`` for a fixture's). Two kinds of line have no test of their own in that map,
and run every test that executed some line of their module instead: lines run only when the module is imported
(module constants, ``def`` and class lines: coverage sees them outside any test in this process, and a subprocess,
which imports afresh, inside its test, which does not make them that test's own), and lines inside numba-compiled
functions (the compiled code is not traced). A line that
a test's fixture executed while setting up (a module- or session-scoped fixture runs in its first test's setup) is
given to every test that shares one of that test's wider-scoped fixtures, since they all read what it built. Tests
that did not pass in the recording run are never chosen; a test that kills a mutant is run once on the unmutated
code, and if it fails there too it is dropped and the mutant run again (an order-dependent test kills nothing).

For each module, Cosmic Ray (``cosmic_ray.commands.init``) lists every mutant of the operators in ``OPERATORS``;
every mutant (``--full``), or a fixed-seed sample (``--sample``, default each module's in ``SAMPLES``), is then
applied one at a time *to the file in this checkout* (Cosmic Ray's ``mutate_and_test`` rewrites the file, runs the
test command, and writes the original back), one pytest process at a time. A mutant whose tests exceed the timeout
(``--timeout-factor`` times the chosen tests' recorded time, plus a margin) counts as killed by timeout, reported in
its own column. The run refuses to start on a checkout whose ``rh_ddp/`` has uncommitted changes, or where the
tests would import rh_ddp from somewhere else, and checks after every mutant that the file was restored.

``--schedule`` runs the modules one after another (smallest first) writing every mutant's result as it comes
(Cosmic Ray's session database ``<module>.sqlite``) and each finished module's row (``<module>.json``); the same
command run again resumes where it stopped (a module whose source changed starts over), and ``--hours`` stops it
after the mutant in progress once that much time has passed: a full run of rh_ddp/ spread over a few sittings.

numba: the kernels are compiled with ``cache=True``. A stale on-disk cache would run the unmutated kernels and
hide every mutant of a module with compiled functions, so each of its mutants runs with ``NUMBA_CACHE_DIR`` set to a
fresh empty directory (it recompiles, which is why those mutants are slow); the other modules' mutants share one
cache directory, filled by their first runs, since their kernels are unchanged.

Outputs in ``--out`` (default ``rh-ddp-output/mutation``): ``score.txt`` (the table), ``survivors.diff`` (each
surviving mutant's operator and diff), ``results.json``, ``coverage-<hash>.json`` (the map), and Cosmic Ray's
session databases ``<module>.sqlite`` (``cr-report <module>.sqlite`` reads them).
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import random
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "rh_ddp"

# The operators applied: one replacement per arithmetic operator (+ <-> -, * <-> /, ** -> *), each comparison
# moved across its boundary or negated, `not` added to or dropped from a condition, True <-> False, and <-> or,
# numbers +1 and -1, a for loop that runs zero times, break <-> continue. Left out: Cosmic Ray's exhaustive
# operator cross-products (+ -> <<, & ...), which mostly give mutants that raise at once, and the variable
# replacer/inserter and decorator remover (removing @njit gives equivalent, only slower, code).
OPERATORS = re.compile(
    r"core/(ReplaceBinaryOperator_(Add_Sub|Sub_Add|Mul_Div|Div_Mul|Pow_Mul|FloorDiv_Div|Mod_FloorDiv)"
    r"|ReplaceComparisonOperator_(Lt_LtE|LtE_Lt|Gt_GtE|GtE_Gt|Eq_NotEq|NotEq_Eq|Is_IsNot|IsNot_Is|In_NotIn|NotIn_In)"
    r"|ReplaceUnaryOperator_(USub_UAdd|Delete_Not)|ReplaceTrueWithFalse|ReplaceFalseWithTrue|ReplaceAndWithOr"
    r"|ReplaceOrWithAnd|AddNot|NumberReplacer|ZeroIterationForLoop|ReplaceBreakWithContinue"
    r"|ReplaceContinueWithBreak)$")

#: The default sample of a module (mutants tested without --full; None: every mutant), and for the others
#: DEFAULT_SAMPLE. The sizes of the earlier runs, kept so that their tables can be repeated.
SAMPLES = {"lse": None, "lower_bound": None, "constraints": 20, "riccati": 25, "rollout": 10, "solver": 30,
           "kernels": 6, "scenario_tree": 30, "io": 30, "adaptive_policy": None}
DEFAULT_SAMPLE = 20

#: The files whose contents decide what the tests execute: the coverage map is recorded again when one changes.
TREE = ("rh_ddp", "tests", "examples", "robots", "urdf", "csrc", "pyproject.toml", "setup.py")

#: A decorator that compiles its function with numba (the kernels' ``njit_cached``, rh_ddp.jit, wraps ``numba.njit``).
JIT = re.compile(r"(^|\.)(_?n?jit|njit_cached|vectorize|guvectorize|cfunc|stencil)\b")

#: Environment variable naming the file the recording run's plugin hooks (below) write each test's facts to.
META_ENV = "RH_DDP_MUTATION_META"


# -- modules ---------------------------------------------------------------------------------------------------------
def all_modules(root: Path = REPO) -> list[str]:
    """Every module of the package, as dotted names below it ("lse", "sim.model"), sorted."""
    base = root / PACKAGE
    return sorted(".".join(p.relative_to(base).with_suffix("").parts) for p in base.rglob("*.py")
                  if "__pycache__" not in p.parts)


def module_file(name: str) -> str:
    """The path, relative to the repository, of the module ``name`` ("sim.model" -> "rh_ddp/sim/model.py")."""
    return f"{PACKAGE}/{name.replace('.', '/')}.py"


def _module_name(text: str) -> str:
    """A module given on the command line, by dotted name or by path."""
    name = text.removesuffix(".py").replace("/", ".").removeprefix(f"{PACKAGE}.")
    if not (REPO / module_file(name)).is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such module in {REPO / PACKAGE}")
    return name


# -- the coverage map ------------------------------------------------------------------------------------------------
def tree_hash(root: Path = REPO) -> str:
    """sha256 over the paths and contents of the files of ``TREE`` that git tracks or would track (ignored files,
    such as the compiled extension and caches, left out)."""
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z", "--", *TREE],
                            cwd=root, capture_output=True, check=True).stdout.split(b"\0")
    h = hashlib.sha256()
    for rel in sorted(set(filter(None, listed))):
        path = root / rel.decode()
        if path.is_file():
            h.update(rel + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def run_env(root: Path, extra: dict | None = None) -> dict:
    """The environment of every pytest run: this checkout first on the path (so that its rh_ddp, mutated, is the one
    imported, and this module is importable as the recording plugin), no bytecode written."""
    path = os.pathsep.join([str(root), str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
    return dict(os.environ, PYTHONPATH=path, PYTHONDONTWRITEBYTECODE="1", **(extra or {}))


def record_coverage(root: Path, out: Path, tests: str | list[str] = "tests", package: str = PACKAGE,
                    log=print) -> Path:
    """Run the suite ``tests`` (a folder, or a list of pytest arguments) of the project at ``root`` once under
    coverage, one context per test, and write the map (:class:`TestMap`'s JSON) to ``out/coverage-<hash>.json``,
    the hash of the tree and of ``tests``; an existing map of the same is reused."""
    tests = [tests] if isinstance(tests, str) else list(tests)
    digest = tree_hash(root) if tests == ["tests"] else hashlib.sha256(
        (tree_hash(root) + "\0" + "\0".join(tests)).encode()).hexdigest()[:16]
    path = out / f"coverage-{digest}.json"
    if path.exists():
        return path
    work = Path(tempfile.mkdtemp(prefix="rh-ddp-mut-cov-"))
    try:
        meta = work / "tests.json"
        cmd = [sys.executable, "-m", "pytest", *tests, "-q", "--no-header", "-p", "no:cacheprovider",
               "-p", "benchmarks.mutation", f"--cov={package}", "--cov-context=test", "--cov-report=",
               f"--cov-config={work / 'coveragerc'}"]
        # patch = subprocess: the Python subprocesses of a test are measured too (the CLI's tests run rh-ddp so),
        # each under its test's context (_label_subprocesses), into data files of their own combined below
        (work / "coveragerc").write_text(f"[run]\ndata_file = {work / 'coverage'}\npatch = subprocess\n")
        log(f"recording which tests execute which lines ({' '.join(tests)} under coverage, once for {digest}): "
            f"{shlex.join(cmd)}")
        t0 = time.perf_counter()
        env = run_env(root, {META_ENV: str(meta), "COVERAGE_FILE": str(work / "coverage")})
        proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
        if not meta.exists():
            sys.exit(f"the recording run wrote no test list (exit {proc.returncode}):\n{proc.stdout[-3000:]}"
                     f"{proc.stderr[-3000:]}")
        test_map = TestMap.from_coverage(work / "coverage", json.loads(meta.read_text()), root, package)
        passed = sum(m["passed"] for m in test_map.tests.values())
        log(f"  {len(test_map.tests)} tests collected, {passed} passed (the others, failed, skipped or deselected, "
            f"are never chosen), in {time.perf_counter() - t0:.0f} s")
        out.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".part")
        tmp.write_text(json.dumps(test_map.to_json()))
        tmp.replace(path)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return path


class TestMap:
    """Which tests executed which statements: ``lines[file][line]`` the contexts (``nodeid|setup``, ``nodeid|run``,
    ``nodeid|teardown``, or "" outside any test) that executed ``line`` of ``file`` (relative to the repository);
    ``tests[nodeid]`` each test's recorded time, whether it passed, and its fixtures wider than a function."""

    __test__ = False  # (not a pytest test class)

    def __init__(self, lines: dict[str, dict[int, list[str]]], tests: dict[str, dict], root: Path = REPO):
        self.lines, self.tests, self.root = lines, tests, root
        self._sources: dict[str, tuple[set, dict]] = {}
        self._sharing = {}
        by_fixture: dict[str, set] = {}
        for nodeid, m in tests.items():
            for fixture in m["fixtures"]:
                by_fixture.setdefault(fixture, set()).add(nodeid)
        for nodeid, m in tests.items():
            self._sharing[nodeid] = set().union(*(by_fixture[f] for f in m["fixtures"])) if m["fixtures"] else set()

    @classmethod
    def from_coverage(cls, data_file: Path, tests: dict[str, dict], root: Path, package: str) -> TestMap:
        from coverage import CoverageData

        data = CoverageData(basename=str(data_file))
        data.read()
        base = (root / package).resolve()
        lines = {}
        for measured in data.measured_files():
            path = Path(measured).resolve()
            if path.is_relative_to(base):
                by_line = data.contexts_by_lineno(measured)
                lines[str(path.relative_to(root.resolve()))] = {int(k): sorted(v) for k, v in by_line.items()}
        return cls(lines, tests, root)

    def to_json(self) -> dict:
        return {"lines": self.lines, "tests": self.tests}

    @classmethod
    def load(cls, path: Path, root: Path = REPO) -> TestMap:
        raw = json.loads(path.read_text())
        return cls({f: {int(k): v for k, v in by_line.items()} for f, by_line in raw["lines"].items()},
                   raw["tests"], root)

    def _passing(self, nodeids) -> list[str]:
        """The tests among ``nodeids`` that passed in the recording run, fastest first (ties by name)."""
        return sorted((t for t in set(nodeids) if t in self.tests and self.tests[t]["passed"]),
                      key=lambda t: (self.tests[t]["seconds"], t))

    def _expand(self, contexts) -> set[str]:
        """The tests behind coverage contexts, each fixture's work (setup, teardown) given to every test that shares
        one of its test's wider-scoped fixtures."""
        chosen = set()
        for ctx in filter(None, contexts):
            nodeid, _, phase = ctx.rpartition("|")
            chosen.add(nodeid)
            if phase.removeprefix(SUBPROCESS) != "run":  # a fixture's work, maybe one that later tests share
                chosen |= self._sharing.get(nodeid, set())
        return chosen

    def tests_for_lines(self, file: str, lines) -> list[str]:
        """The tests that executed any of ``lines`` of ``file`` (or read a fixture that did), fastest first."""
        executed = self.lines.get(file, {})
        return self._passing(self._expand(ctx for line in lines for ctx in executed.get(line, [])))

    def module_tests(self, file: str) -> list[str]:
        """Every test that executed some line of ``file`` (or read a fixture that did)."""
        return self._passing(self._expand(ctx for ctxs in self.lines.get(file, {}).values() for ctx in ctxs))

    def tests_for_line(self, file: str, line: int) -> tuple[list[str], str]:
        """The tests a mutant of ``line`` of ``file`` runs, fastest first, and why them: "line" (the tests that
        executed its statement), or "import", "compiled", "uncovered" (no test executed it inside a test: the tests
        of its module, see the module's docstring)."""
        if file not in self._sources:
            source = (self.root / file).read_text()
            self._sources[file] = compiled_lines(source), statement_lines(source)
        compiled, statements = self._sources[file]
        if line in compiled:
            return self.module_tests(file), "compiled"
        contexts = self.lines.get(file, {}).get(statements.get(line, line), [])
        here = [c for c in contexts if f"|{SUBPROCESS}" not in c]  # this process's (import: "")
        chosen = self._passing(self._expand(contexts))
        if chosen and here != [""]:  # run by a test here, or only in tests' subprocesses
            return chosen, "line"
        # run at import only (here; a subprocess imports afresh inside its test), or by no test
        return self.module_tests(file), "import" if contexts else "uncovered"

    def seconds(self, nodeids) -> float:
        return float(sum(self.tests[t]["seconds"] for t in nodeids))


def statement_lines(source: str) -> dict[int, int]:
    """Each line of ``source`` -> the first line of the innermost statement holding it: the line coverage records
    for a statement that spans several lines."""
    spans = sorted(((node.end_lineno - node.lineno, node.lineno, node.end_lineno)
                    for node in ast.walk(ast.parse(source)) if isinstance(node, ast.stmt)), reverse=True)
    first = {}
    for _, lo, hi in spans:  # widest first: the innermost statement writes last
        for line in range(lo, hi + 1):
            first[line] = lo
    return first


def compiled_lines(source: str) -> set[int]:
    """The lines of the bodies of the functions that numba compiles (a decorator matching ``JIT``)."""
    lines = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and any(
                JIT.search(ast.unparse(d.func if isinstance(d, ast.Call) else d)) for d in node.decorator_list):
            lines.update(range(node.body[0].lineno, node.end_lineno + 1))
    return lines


# -- the recording run's pytest hooks (``-p benchmarks.mutation``; inert unless META_ENV is set) ----------------------
_RECORDED: dict[str, dict] = {}


def pytest_collection_modifyitems(session, config, items) -> None:
    if not os.environ.get(META_ENV):
        return
    root = Path(str(config.rootpath)).resolve()
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs if info is not None else {}
        # the project's own fixtures wider than a function (pytest's tmp_path_factory, shared by every test that
        # asks for tmp_path, builds nothing of the project's)
        wider = sorted(f"{name}@{d[-1].baseid}" for name, d in defs.items()
                       if d and d[-1].scope != "function" and _defined_under(d[-1].func, root))
        _RECORDED[item.nodeid] = {"seconds": 0.0, "passed": False, "fixtures": wider}


#: what coverage's ``patch = subprocess`` hands the Python subprocesses of the recording run (their configuration)
PROCESS_CONFIG = "COVERAGE_PROCESS_CONFIG"
#: the phase prefix of a context recorded in a test's subprocess (``<nodeid>|sub-run``): such a process imports
#: the package afresh, so its import-time lines carry the test's context, which this process's never do
SUBPROCESS = "sub-"
_PROCESS_CONFIG_BASE: list[str] = []


def _label_subprocesses(item, phase: str) -> None:
    """The subprocesses a test starts in ``phase`` (its fixtures' setup, its call, their teardown) record their lines
    under the test's own context, as pytest-cov labels the lines of this process: the configuration coverage passes
    them, with its static context set to ``<nodeid>|sub-<phase>``."""
    if not os.environ.get(META_ENV) or PROCESS_CONFIG not in os.environ:
        return
    from coverage.config import CoverageConfig

    if not _PROCESS_CONFIG_BASE:
        _PROCESS_CONFIG_BASE.append(os.environ[PROCESS_CONFIG])
    config = CoverageConfig.deserialize(_PROCESS_CONFIG_BASE[0])
    config.context = f"{item.nodeid}|{SUBPROCESS}{phase}"
    os.environ[PROCESS_CONFIG] = config.serialize()


def pytest_runtest_setup(item) -> None:
    _label_subprocesses(item, "setup")


def pytest_runtest_call(item) -> None:
    _label_subprocesses(item, "run")


def pytest_runtest_teardown(item) -> None:
    _label_subprocesses(item, "teardown")


def _defined_under(func, root: Path) -> bool:
    code = getattr(getattr(func, "__wrapped__", func), "__code__", None)
    return code is not None and Path(code.co_filename).resolve().is_relative_to(root)


def pytest_runtest_logreport(report) -> None:
    if os.environ.get(META_ENV) and report.nodeid in _RECORDED:
        m = _RECORDED[report.nodeid]
        m["seconds"] = round(m["seconds"] + report.duration, 3)
        m["ran"] = m.get("ran", False) or (report.when == "call" and report.passed)
        m["failed"] = m.get("failed", False) or not report.passed


def pytest_sessionfinish(session, exitstatus) -> None:
    path = os.environ.get(META_ENV)
    if path:  # a test passed when its call passed and no phase failed (a deselected test never ran: not passed)
        for m in _RECORDED.values():
            m["passed"] = m.pop("ran", False) and not m.pop("failed", False)
        Path(path).write_text(json.dumps(_RECORDED))


# -- one module's run ------------------------------------------------------------------------------------------------
def _sample(items, k: int | None, seed: int):
    """The allowed mutants of a module in source order, then a fixed-seed sample of k of them (all if k is None)."""
    items = sorted(items, key=lambda it: (it.mutations[0].start_pos, it.mutations[0].operator_name,
                                          it.mutations[0].occurrence))
    if k is None or k >= len(items):
        return items
    chosen = set(random.Random(seed).sample(range(len(items)), k))
    return [it for i, it in enumerate(items) if i in chosen]


def tests_command(nodeids: list[str], args_file: Path) -> str:
    """The command that runs ``nodeids`` in order, stopping at the first failure (the ids are read from
    ``args_file``, pytest's ``@file``: a mutant's list may hold hundreds)."""
    args_file.write_text("\n".join(nodeids) + "\n")
    return shlex.join([sys.executable, "-m", "pytest", "-x", "-q", "--no-header", "-p", "no:cacheprovider",
                       f"@{args_file}"])


#: pytest's short summary line of a failed test (its id may hold spaces, in a parameter: "[x0=(0.3, 0.8)]").
FAILED = re.compile(r"^(?:FAILED|ERROR) (.+?)(?: - .*)?$", re.M)


def killers_first(killers: list[str], killer: str) -> list[str]:
    """``killers`` with ``killer`` moved (or added) to the front."""
    return [killer] + [t for t in killers if t != killer]


def in_killer_order(tests: list[str], killers: list[str]) -> list[str]:
    """The same tests, those that killed an earlier mutant of the module first (the latest killer first), then the
    rest in their order (fastest first): a mutant's neighbours on the same lines are mostly killed by the same test,
    and ``-x`` stops there. The set run, and so every verdict, is unchanged; only a killed mutant's time is."""
    chosen = set(tests)
    first = [t for t in killers if t in chosen]
    firsts = set(first)
    return first + [t for t in tests if t not in firsts]


def first_failure(output: str) -> str | None:
    found = FAILED.search(output or "")
    return found.group(1) if found else None


def _passes_unmutated(nodeid: str, work: Path, env: dict) -> bool:
    cmd = tests_command([nodeid], work / "check.txt")
    return subprocess.run(shlex.split(cmd), cwd=REPO, env=env, capture_output=True).returncode == 0


def _kind(result) -> str:
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    if result.worker_outcome is not WorkerOutcome.NORMAL:
        return "incompetent"
    if result.test_outcome is TestOutcome.SURVIVED:
        return "survived"
    if result.test_outcome is TestOutcome.KILLED:
        return "timeout" if result.output == "timeout" else "killed"
    return "incompetent"


def _module_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


class Stop(Exception):
    """The run's time (``--hours``) is up, or it was asked to stop: the mutant in progress was finished."""


def run_module(name: str, k: int | None, seed: int, timeout_factor: float, out: Path, warm: str, test_map: TestMap,
               log, resume: bool = False, deadline: float = float("inf")) -> dict:
    """Test the mutants of one module (each against :meth:`TestMap.tests_for_line`) and return its row. With
    ``resume``, a session database left by the same selection of the same source goes on where it stopped."""
    from cosmic_ray.commands.init import init
    from cosmic_ray.mutating import mutate_and_test
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    path = module_file(name)
    module = REPO / path
    original = module.read_text()
    compiled = bool(compiled_lines(original))
    db_path, meta_path = out / f"{name}.sqlite", out / f"{name}.selection.json"
    selection = {"module": path, "source": _module_digest(module), "sample": k, "seed": seed}
    fresh = not (resume and db_path.exists() and meta_path.exists()
                 and json.loads(meta_path.read_text()) == selection)
    if fresh and db_path.exists():
        db_path.unlink()
    work = Path(tempfile.mkdtemp(prefix="rh-ddp-mut-"))
    env = run_env(REPO)
    dropped: set[str] = set()  # tests that fail on the unmutated code when run on their own
    verified: set[str] = set()
    t_start = time.perf_counter()
    os.chdir(REPO)  # the test ids are relative to the repository
    try:
        with use_db(str(db_path), WorkDB.Mode.create) as db:
            if fresh:
                init([Path(path)], db, {})
                items = list(db.pending_work_items)
                allowed = [it for it in items if OPERATORS.match(it.mutations[0].operator_name)]
                chosen_ids = {it.job_id for it in _sample(allowed, k, seed)}
                skipped = [it.job_id for it in items if it.job_id not in chosen_ids]
                if skipped:
                    db.set_multiple_results(skipped, WorkResult(output="not in the sample or operator set",
                                                                worker_outcome=WorkerOutcome.SKIPPED))
                meta_path.write_text(json.dumps(selection))
            pending = _sample(db.pending_work_items, None, seed)
            total = len([1 for _, r in db.completed_work_items if r.worker_outcome is not WorkerOutcome.SKIPPED])
            total += len(pending)
            log(f"{name}: {total - len(pending)} of {total} mutants already tested, {len(pending)} to go"
                + (" (numba-compiled functions: each mutant recompiles)" if compiled else ""))
            # the tests that killed this module's mutants so far, the latest first: tried first on the next ones
            killers: list[str] = []
            for _, done in db.completed_work_items:
                found = first_failure(done.output) if _kind(done) == "killed" else None
                if found is not None and "::" in found:
                    killers = killers_first(killers, found)
            for i, item in enumerate(pending):
                if time.time() > deadline:
                    raise Stop()
                m = item.mutations[0]
                tests, why = test_map.tests_for_line(path, m.start_pos[0])
                tests = in_killer_order(tests, killers)
                while True:
                    tests = [t for t in tests if t not in dropped]
                    timeout = timeout_factor * test_map.seconds(tests) + 60.0
                    cache = tempfile.mkdtemp(prefix="rh-ddp-mut-numba-") if compiled else warm
                    os.environ.update(env, NUMBA_CACHE_DIR=cache)
                    t0 = time.perf_counter()
                    # (a line that no test executes survives: the mutant is applied, for its diff, and nothing run)
                    cmd = (tests_command(tests, work / "tests.txt") if tests
                           else shlex.join([sys.executable, "-c", "print('no test executes this line')"]))
                    result = mutate_and_test(item.mutations, cmd, timeout)
                    dt = time.perf_counter() - t0
                    if compiled:
                        shutil.rmtree(cache, ignore_errors=True)
                    if module.read_text() != original:
                        module.write_text(original)
                        sys.exit(f"{path} was not restored after a mutant; restored it, stopping.")
                    killer = first_failure(result.output) if _kind(result) == "killed" else None
                    if killer is None or "::" not in killer or killer in verified:  # (a collection error: kept)
                        break
                    os.environ["NUMBA_CACHE_DIR"] = warm
                    if _passes_unmutated(killer, work, env):
                        verified.add(killer)
                        break
                    log(f"  {killer} fails on the unmutated code too: dropped, the mutant runs again")
                    dropped.add(killer)
                db.set_result(item.job_id, result)
                kind = _kind(result)
                if killer is not None and "::" in killer and killer not in dropped:
                    killers = killers_first(killers, killer)
                log(f"  [{total - len(pending) + i + 1}/{total}] {kind:11s} {dt:6.1f} s  {path}:{m.start_pos[0]} "
                    f"{m.operator_name.removeprefix('core/')} #{m.occurrence}  ({len(tests)} tests, {why}"
                    + (f"; killed by {killer}" if killer else "") + ")")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    row = report(out, [name])[0]
    row.update(seconds=round(time.perf_counter() - t_start, 1), dropped_tests=sorted(dropped))
    return row


# -- tables ----------------------------------------------------------------------------------------------------------
def table(rows: list[dict]) -> str:
    head = (f"{'module':22s} {'in file':>7s} {'tested':>7s} {'killed':>6s} {'timeout':>7s} {'survived':>8s} "
            f"{'incompetent':>11s} {'score':>6s} {'time [s]':>8s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['module']:22s} {r['run_operators']:7d} {r['mutants']:7d} {r['killed']:6d} "
                     f"{r['timeout']:7d} {r['survived']:8d} {r['incompetent']:11d} {r['score']:6.1%} "
                     + (f"{r['seconds']:8.0f}" if r["seconds"] == r["seconds"] else f"{'–':>8s}"))
    tot = {key: sum(r[key] for r in rows) for key in ("run_operators", "mutants", "killed", "timeout", "survived",
                                                       "incompetent", "seconds")}
    tested = tot["killed"] + tot["timeout"] + tot["survived"]
    score = (tot["killed"] + tot["timeout"]) / tested if tested else float("nan")
    lines.append("-" * len(head))
    seconds = f"{tot['seconds']:8.0f}" if tot["seconds"] == tot["seconds"] else f"{'–':>8s}"
    lines.append(f"{'total':22s} {tot['run_operators']:7d} {tot['mutants']:7d} {tot['killed']:6d} "
                 f"{tot['timeout']:7d} {tot['survived']:8d} {tot['incompetent']:11d} {score:6.1%} {seconds}")
    lines += [f"{r['module']}: {r['pending']} chosen mutants not tested yet (the run was stopped)"
              for r in rows if r.get("pending")]
    return "\n".join(lines)


def _write_survivors(out: Path, rows: list[dict]) -> None:
    with open(out / "survivors.diff", "w") as fh:
        for r in rows:
            for s in r["survivors"]:
                fh.write(f"# {s['module']}:{s['line']} in {s['definition']}: {s['operator']} #{s['occurrence']}\n"
                         f"{s['diff']}\n\n")


def report(out: Path, modules: list[str]) -> list[dict]:
    """The table's rows from the session databases of a run in ``out`` (also of one stopped part-way: a module
    whose database is missing is left out, mutants not yet tested are not counted)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome

    rows = []
    for name in modules:
        db_path = out / f"{name}.sqlite"
        if not db_path.exists():
            continue
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            all_items = db.work_items
            done = db.completed_work_items
        counts = {"killed": 0, "timeout": 0, "survived": 0, "incompetent": 0}
        survivors = []
        pending = len(all_items) - len(done)
        for item, result in sorted(done, key=lambda pair: pair[0].mutations[0].start_pos):
            if result.worker_outcome is WorkerOutcome.SKIPPED:
                continue
            kind = _kind(result)
            counts[kind] += 1
            if kind == "survived":
                m = item.mutations[0]
                survivors.append({"module": module_file(name), "operator": m.operator_name, "occurrence": m.occurrence,
                                  "line": m.start_pos[0], "definition": m.definition_name, "diff": result.diff,
                                  "output": result.output[-300:] if result.output else ""})
        tested = counts["killed"] + counts["timeout"] + counts["survived"]
        rows.append({"module": name, "file": module_file(name), "all_operators": len(all_items),
                     "run_operators": sum(bool(OPERATORS.match(it.mutations[0].operator_name)) for it in all_items),
                     "mutants": sum(counts.values()), **counts,
                     "score": (counts["killed"] + counts["timeout"]) / tested if tested else float("nan"),
                     "seconds": float("nan"), "survivors": survivors, "pending": pending})
    return rows


def recheck(out: Path, modules: list[str], tests: list[str], log, only: list[str] | None = None,
            numba_cache: Path | None = None) -> str:
    """Apply each surviving mutant of a finished run again (from its session database in ``out``) and run
    ``tests`` against it: which survivors those tests kill (to check new tests, or tests outside the subset)."""
    from cosmic_ray.mutating import mutate_and_test
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    os.chdir(REPO)
    env = run_env(REPO)
    work = Path(tempfile.mkdtemp(prefix="rh-ddp-mut-"))
    cmd = tests_command(tests, work / "tests.txt")
    warm = str(numba_cache.resolve()) if numba_cache else tempfile.mkdtemp(prefix="rh-ddp-mut-numba-")
    proc = subprocess.run(shlex.split(cmd), cwd=REPO, env=dict(env, NUMBA_CACHE_DIR=warm), capture_output=True,
                          text=True)
    if proc.returncode != 0:
        sys.exit(f"the tests fail on the unmutated code ({' '.join(tests)}):\n{proc.stdout[-3000:]}")
    lines, killed, total = [], 0, 0
    for name in modules:
        db_path = out / f"{name}.sqlite"
        if not db_path.exists():
            continue
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            survivors = sorted((item for item, result in db.completed_work_items
                                if result.worker_outcome is WorkerOutcome.NORMAL
                                and result.test_outcome is TestOutcome.SURVIVED),
                               key=lambda it: it.mutations[0].start_pos)
        module = REPO / module_file(name)
        original = module.read_text()
        compiled = bool(compiled_lines(original))
        for item in survivors:
            if only and f"{module_file(name)}:{item.mutations[0].start_pos[0]}" not in only:
                continue
            cache = tempfile.mkdtemp(prefix="rh-ddp-mut-numba-") if compiled else warm
            os.environ.update(env, NUMBA_CACHE_DIR=cache)
            result = mutate_and_test(item.mutations, cmd, 600.0)
            if cache != warm:
                shutil.rmtree(cache, ignore_errors=True)
            if module.read_text() != original:
                module.write_text(original)
                sys.exit(f"{module} was not restored after a mutant; restored it, stopping.")
            m = item.mutations[0]
            outcome = "killed" if result.test_outcome is TestOutcome.KILLED else "survived"
            killed += outcome == "killed"
            total += 1
            lines.append(f"{outcome:9s} {module_file(name)}:{m.start_pos[0]} "
                         f"{m.operator_name.removeprefix('core/')} #{m.occurrence}")
            log(lines[-1])
    if not numba_cache:
        shutil.rmtree(warm, ignore_errors=True)
    shutil.rmtree(work, ignore_errors=True)
    return "\n".join(lines + [f"{killed} of {total} survivors killed by {' '.join(tests)}"])


# -- the command -----------------------------------------------------------------------------------------------------
def check_checkout(log, mutated: str = PACKAGE) -> None:
    """Refuse a checkout whose ``mutated`` folder (rh_ddp/, or csrc/ for the C++ run) has uncommitted changes (the
    mutants are written into it), or whose tests would import rh_ddp from elsewhere (the mutants would not be
    seen)."""
    dirty = subprocess.run(["git", "status", "--porcelain", "--", mutated], cwd=REPO, capture_output=True,
                           text=True).stdout.strip()
    if dirty:
        sys.exit(f"{mutated}/ has uncommitted changes; the mutants are written into these files, so commit or stash "
                 f"first (after a run that was killed, `git checkout {mutated}` restores a file left mutated):\n"
                 f"{dirty}")
    where = subprocess.run([sys.executable, "-c", f"import {PACKAGE}; print({PACKAGE}.__file__)"], cwd=REPO,
                           env=run_env(REPO), capture_output=True, text=True).stdout.strip()
    if Path(where).resolve().parent != (REPO / PACKAGE).resolve():
        sys.exit(f"the tests would import {PACKAGE} from {where or '(nowhere: it does not import)'}, not from "
                 f"{REPO / PACKAGE}: the mutants would not be seen")


def _order_by_size(modules: list[str]) -> list[str]:
    """Smallest module first (by its lines measured), so that a stopped schedule has finished the most modules."""
    return sorted(modules, key=lambda n: ((REPO / module_file(n)).read_text().count("\n"), n))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.mutation", description=__doc__.split("\n\n")[0])
    ap.add_argument("--modules", nargs="+", type=_module_name, default=None, metavar="MODULE",
                    help="modules of rh_ddp/ by dotted name or path (default: every module with a default sample "
                         "in SAMPLES; with --schedule, every module of rh_ddp/)")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--sample", type=int, default=-1,
                       help=f"mutants tested per module (default: each module's own in SAMPLES, else "
                            f"{DEFAULT_SAMPLE})")
    group.add_argument("--full", "--all", dest="full", action="store_true",
                       help="test every mutant of the run's operators")
    ap.add_argument("--schedule", action="store_true",
                    help="the modules one after another, smallest first, each mutant's result written as it comes; "
                         "the same command again resumes where it stopped")
    ap.add_argument("--hours", type=float, default=None,
                    help="with --schedule: stop after the mutant in progress once this many hours have passed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout-factor", type=float, default=3.0)
    ap.add_argument("--out", type=Path, default=REPO / "rh-ddp-output" / "mutation")
    ap.add_argument("--numba-cache", type=Path, default=None,
                    help="the unmutated kernels' numba cache for the modules without compiled functions, kept "
                         "across runs (default: a temporary directory, compiled afresh)")
    ap.add_argument("--map-tests", nargs="+", default=["tests"], metavar="PYTEST_ARG",
                    help="the tests the coverage map is recorded over (default: the whole suite, tests/); a part of "
                         "it makes a map that knows only those tests")
    ap.add_argument("--map-marker", default=None, metavar="EXPR",
                    help="record the map over the tests that pytest -m EXPR selects only (e.g. 'not slow')")
    ap.add_argument("--map", action="store_true",
                    help="instead of a run: record (or reuse) the coverage map and print, per module, how many "
                         "mutants it has and the tests their lines choose")
    ap.add_argument("--report", action="store_true",
                    help="instead of a run: the table of the run in --out, from its session databases")
    ap.add_argument("--recheck", nargs="+", metavar="TEST",
                    help="instead of a run: apply each survivor of the run in --out again and run these tests")
    ap.add_argument("--only", nargs="+", metavar="FILE:LINE", help="--recheck only the survivors at these lines")
    args = ap.parse_args(argv)
    if args.hours is not None and not args.schedule:
        ap.error("--hours goes with --schedule")
    modules = args.modules or (all_modules() if args.schedule or args.report else list(SAMPLES))
    args.out = args.out.resolve()
    args.out.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    if args.report:
        rows = report(args.out, modules)
        print(table(rows))
        _write_survivors(args.out, rows)
        return 0
    check_checkout(log)
    if args.recheck:
        print(recheck(args.out, modules, args.recheck, log, args.only, args.numba_cache))
        return 0
    # Stop cleanly on SIGTERM as on Ctrl-C: Cosmic Ray writes the mutated file back on the way out.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    map_tests = args.map_tests + (["-m", args.map_marker] if args.map_marker else [])
    test_map = TestMap.load(record_coverage(REPO, args.out, map_tests, log=log))
    if args.map:
        print(map_summary(modules, test_map))
        return 0

    t0 = time.perf_counter()
    deadline = time.time() + 3600.0 * args.hours if args.hours else float("inf")
    if args.schedule:
        modules = _order_by_size(modules)
    warm = str(args.numba_cache.resolve()) if args.numba_cache else tempfile.mkdtemp(prefix="rh-ddp-mut-numba-")
    rows, stopped = [], False
    try:
        for name in modules:
            k = None if args.full else (SAMPLES.get(name, DEFAULT_SAMPLE) if args.sample == -1 else args.sample)
            try:
                row = run_module(name, k, args.seed, args.timeout_factor, args.out, warm, test_map, log,
                                 resume=args.schedule, deadline=deadline)
            except (Stop, KeyboardInterrupt):
                stopped = True
                log(f"stopped in {name}; run the same command again to go on")
                break
            rows.append(row)
            (args.out / f"{name}.json").write_text(json.dumps(row, indent=1) + "\n")
    finally:
        if not args.numba_cache:
            shutil.rmtree(warm, ignore_errors=True)
    if args.schedule:  # every module the schedule has touched so far, this sitting's and earlier ones'
        rows = report(args.out, modules)
        for row in rows:
            done = args.out / f"{row['module']}.json"
            if done.exists() and not row["pending"]:
                row["seconds"] = json.loads(done.read_text())["seconds"]
    what = "every mutant" if args.full else "a sample of each module"
    text = (f"mutation testing, Cosmic Ray, tests chosen by coverage, {date.today().isoformat()}, seed {args.seed} "
            f"({what}), {time.perf_counter() - t0:.0f} s{' (stopped)' if stopped else ''}\n" + table(rows))
    print(text)
    (args.out / "score.txt").write_text(text + "\n")
    _write_survivors(args.out, rows)
    (args.out / "results.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 130 if stopped else 0


def map_summary(modules: list[str], test_map: TestMap) -> str:
    """Per module: its mutants of the run's operators, how their tests were chosen, and the recorded seconds of the
    tests a mutant runs (median and largest: what a survivor costs)."""
    from cosmic_ray.commands.init import init
    from cosmic_ray.work_db import WorkDB, use_db

    lines = [f"{'module':22s} {'mutants':>7s} {'by line':>7s} {'by module':>9s} {'median s':>8s} {'max s':>7s} "
             f"{'sum s':>8s}"]
    with tempfile.TemporaryDirectory() as tmp:
        for name in modules:
            with use_db(str(Path(tmp) / f"{name}.sqlite"), WorkDB.Mode.create) as db:
                init([REPO / module_file(name)], db, {})
                items = [it for it in db.pending_work_items if OPERATORS.match(it.mutations[0].operator_name)]
            chosen = [test_map.tests_for_line(module_file(name), it.mutations[0].start_pos[0]) for it in items]
            secs = sorted(test_map.seconds(t) for t, _ in chosen)
            by_line = sum(why == "line" for _, why in chosen)
            med = secs[len(secs) // 2] if secs else 0.0
            lines.append(f"{name:22s} {len(items):7d} {by_line:7d} {len(items) - by_line:9d} {med:8.0f} "
                         f"{max(secs, default=0):7.0f} {sum(secs):8.0f}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
