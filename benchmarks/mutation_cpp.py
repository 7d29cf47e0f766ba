"""``python -m benchmarks.mutation_cpp``: mutation testing of the compiled contact node, csrc/contact_node.cpp; each
mutant built and checked against the tests that call the part of the node it mutates; a score table on stdout.

Not part of CI (pytest collects ``tests/`` only). Needs the ``mutation`` extra (universalmutator) and a C++ compiler
with the Pinocchio headers setup.py builds against: ``pip install -e ".[test,mutation]"``. Run it in a clone of the
repository made for the purpose: each mutant is written into its ``csrc/contact_node.cpp`` and built into its
``rh_ddp/`` (both restored after every mutant).

The mutants. universalmutator's regular-expression rules for C++ (``universal.rules``, ``c_like.rules``,
``cpp.rules``: operators and comparisons swapped, constants moved by one, statements commented out, arguments
swapped, conditions forced true or false, ...) list every mutant of every line; lines that are comments,
preprocessor directives, blank, or outside any definition are left out (:func:`candidates`), and so are the
``break;`` and ``continue;`` insertions (outside a loop they do not compile; inside one, commenting out the
statements after them does the same), comparison rules on a template's brackets (:func:`template_bracket`),
numbers changed inside a name (:func:`identifier_digit`), and a line commented out that does not end a statement
or an initialiser with its parentheses closed (a declaration's or a call's first line). Each of these never
compiles here; the rules that set a condition's left operand to true or false seldom do (their match swallows the
statement's start), but are kept: one of them found the closed loop's unchecked inputs. ``--full`` tests every one; ``--sample K`` (default 40) a fixed-seed sample.

Which tests a mutant runs. Python's coverage cannot see inside the extension, so a mutant's tests are chosen by
what calls the code it mutates: the file is split into its top-level definitions (:func:`definitions`); a
definition's *family* is the Python wrapper in rh_ddp/compiled.py that reaches it (``Node`` and ``make``: the
contact node, :class:`rh_ddp.compiled.ContactNode`; ``RowsNode`` and ``make_rows``: the planar node,
:class:`rh_ddp.compiled.RowsNode`; ``RowsNode::impact``, ``make_impact``, ``rows_impact``: :class:`ImpactNode`; each
free function its own wrapper), a helper's the families of the definitions that name it, and the entry points
shared by every node (``step``, ``jacobians``, ..., the method table, the module's init) every family
(:func:`families`). The tests are those that executed the wrapper's lines in the coverage map of
``benchmarks.mutation`` (:class:`benchmarks.mutation.TestMap`, recorded or reused as that run does), fastest first,
those that killed an earlier mutant first, ``-x``; with ``CI=1``, so that
``tests/test_compiled_node.py::test_the_compiled_node_is_in_use_in_ci``, run first every time, kills a mutant whose
module builds but is not taken (rh-ddp would quietly fall back to its Python path). A test that kills a mutant is
run once on the unmutated node; if it fails there too it is dropped and the mutant run again.

Outcomes: ``killed``, ``timeout`` (the tests exceeded ``--timeout-factor`` times their recorded time plus a margin:
counted as killed), ``survived``, and ``not built`` (the compiler refused the mutant: not in the score). Each
mutant's result is written as it comes to ``--out``/``cpp.json`` (the same command again resumes; a changed source
starts over), with ``cpp-score.txt`` (the table, by definition) and ``cpp-survivors.diff``. ``--hours`` stops after
the mutant in progress.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import difflib
import hashlib
import io
import json
import random
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCE = "csrc/contact_node.cpp"
WRAPPERS = "rh_ddp/compiled.py"
RULES = ("universal.rules", "c_like.rules", "cpp.rules")
#: the test that fails when the module is built but not taken (run first, with CI=1)
IN_USE = "tests/test_compiled_node.py::test_the_compiled_node_is_in_use_in_ci"
#: the rule that comments a line out, kept only on a line that ends a statement or an initialiser with its
#: parentheses closed (not a declaration's or a call's first line)
COMMENT_OUT = r"\1/*\2*/"
#: the rules left out: a break or continue inserted after a statement
LEFT_OUT = re.compile(r"\\n\\1(break|continue);\\n")
DEFAULT_SAMPLE = 40

#: each definition's own family, by its name: the wrappers of rh_ddp/compiled.py that reach it
OWN_FAMILY = [
    (re.compile(r"^(RowsNode::impact|make_impact|rows_impact)$"), "impact"),
    (re.compile(r"^(RowsNode(::.*)?|make_rows)$"), "rows"),
    (re.compile(r"^(Node(::.*)?|make)$"), "node"),
    (re.compile(r"^(frame_translations|state_difference|state_integrate|quadratic_state_derivatives)$"), None),
]
#: every family's wrappers in rh_ddp/compiled.py: (class or None, function names)
FAMILY_WRAPPERS = {
    "node": [("ContactNode", ["__init__"]), (None, ["contact_node"])],
    "rows": [("RowsNode", ["__init__"]), (None, ["rows_node"])],
    "impact": [("ImpactNode", ["__init__", "project", "velocity"]), (None, ["impact_node"])],
    "frame_translations": [(None, ["frame_translations"])],
    "state_difference": [(None, ["state_difference"])],
    "state_integrate": [(None, ["state_integrate"])],
    "quadratic_state_derivatives": [(None, ["quadratic_state_derivatives"])],
}
ALL = "all"


# -- the source: definitions, families, candidate mutants -----------------------------------------------------------

def code_only(line: str, in_comment: bool) -> tuple[str, bool]:
    """``line`` with comments, string and character literals blanked out, and whether a /* comment runs on."""
    out, i, n = [], 0, len(line)
    while i < n:
        if in_comment:
            end = line.find("*/", i)
            if end < 0:
                return "".join(out), True
            i, in_comment = end + 2, False
        elif line.startswith("//", i):
            break
        elif line.startswith("/*", i):
            in_comment, i = True, i + 2
        elif line[i] in "\"'":
            quote, i = line[i], i + 1
            while i < n and line[i] != quote:
                i += 2 if line[i] == "\\" else 1
            i += 1
            out.append(quote + quote)
        else:
            out.append(line[i])
            i += 1
    return "".join(out), in_comment


def definitions(lines: list[str]) -> list[tuple[int, int, str]]:
    """The top-level definitions of a C++ file (inside its anonymous namespace or outside it): (first line, last line,
    name), 1-based; a template's header line belongs to its definition. The name is the qualified name before the
    first parenthesis (``RowsNode::impact``, ``step``), a struct's or class's own name, or the declared variable
    (``methods``, ``module``)."""
    found, depth, base, start, header, in_comment = [], 0, 0, None, "", False
    for no, raw in enumerate(lines, 1):
        code, in_comment = code_only(raw.rstrip("\n"), in_comment)
        stripped = code.strip()
        if depth == base and start is None:
            if stripped.startswith("namespace") and stripped.endswith("{"):
                depth += 1
                base = depth
                continue
            if not stripped or stripped.startswith("#") or stripped == "}":
                if stripped == "}" and depth > 0:
                    depth -= 1
                    base = depth
                continue
            start, header = no, ""
        if start is not None:
            header += " " + stripped
            depth += code.count("{") - code.count("}")
            ended = depth == base and ("}" in code or stripped.endswith(";"))
            if ended:
                found.append((start, no, _name(header)))
                start = None
    return found


def _name(header: str) -> str:
    head = re.sub(r"^\s*template\s*<[^>]*>", "", header)
    kind = re.match(r"\s*(?:struct|class)\s+(\w+)", head)
    if kind:
        return kind.group(1)
    call = re.search(r"([A-Za-z_][\w:]*)\s*\(", head)
    variable = re.search(r"([A-Za-z_]\w*)\s*(\[\s*\])?\s*=", head)
    if variable and (not call or variable.start() < call.start()):
        return variable.group(1)
    return call.group(1) if call else head.strip().split()[0]


def families(lines: list[str]) -> dict[str, set[str]]:
    """Each definition's families: its own (:data:`OWN_FAMILY`), else those of the definitions whose code names it
    (transitively), else every family (:data:`ALL`: the shared entry points, the method table, the module's init)."""
    defs = definitions(lines)
    bodies = {name: "".join(code_only(l, False)[0] for l in lines[a - 1:b]) for a, b, name in defs}
    own: dict[str, set[str]] = {}
    for _, _, name in defs:
        for pattern, family in OWN_FAMILY:
            if pattern.match(name):
                own[name] = {family or name}
                break
    result: dict[str, set[str]] = {}

    def of(name: str, seen: frozenset) -> set[str]:
        if name in own:
            return own[name]
        short = name.split("::")[-1]
        users = [other for other, body in bodies.items() if other != name and other not in seen
                 and re.search(rf"(?<![\w.>]){re.escape(short)}\b", body)]
        if not users:
            return {ALL}
        out = set().union(*(of(u, seen | {name}) for u in users))
        return {ALL} if ALL in out else out

    for _, _, name in defs:
        result[name] = of(name, frozenset())
    return result


def enclosing(defs: list[tuple[int, int, str]], line: int) -> str | None:
    """The name of the definition holding ``line``, or None outside every definition."""
    for a, b, name in defs:
        if a <= line <= b:
            return name
    return None


def candidates(lines: list[str], mutants) -> list[tuple[int, str, str]]:
    """The mutants tested, (line, the mutated line, rule), from universalmutator's (line, mutated line, (rule,
    origin), ...): inside a definition, on a line with code, not one of :data:`LEFT_OUT`'s insertions, each
    distinct, in source order."""
    defs = definitions(lines)
    code, in_comment = [], False
    for raw in lines:
        text, in_comment = code_only(raw.rstrip("\n"), in_comment)
        code.append(text.strip())
    out, seen = [], set()
    for line, mutated, rule, *_ in mutants:
        rule_text = rule[0] if isinstance(rule, tuple) else str(rule)
        text = code[line - 1]
        if (not text or text.startswith("#") or enclosing(defs, line) is None or LEFT_OUT.search(rule_text)
                or mutated == lines[line - 1] or (line, mutated) in seen or template_bracket(lines[line - 1], mutated)
                or identifier_digit(lines[line - 1], mutated)
                or (COMMENT_OUT in rule_text and not (text[-1:] in (";", ",") and text.count("(") == text.count(")")))):
            continue
        seen.add((line, mutated))
        out.append((line, mutated, rule_text))
    return sorted(out)


def _first_change(original: str, mutated: str) -> int:
    return next((k for k, (a, b) in enumerate(zip(original, mutated)) if a != b), min(len(original), len(mutated)))


def identifier_digit(original: str, mutated: str) -> bool:
    """Whether the mutant's first change is a digit inside a name (``D0`` made ``D(0+1)``), which does not compile."""
    i = _first_change(original, mutated)
    j = i
    while j > 0 and original[j - 1].isdigit():  # the change may land on the number's last digits
        j -= 1
    return 0 < j <= i < len(original) and original[i].isdigit() and (original[j - 1].isalpha() or original[j - 1] == "_")


def template_bracket(original: str, mutated: str) -> bool:
    """Whether the mutant's first change is at (or just after) a ``<`` or ``>`` written against the word before it
    (``vector<int>``, ``Map<VectorXd>``): a template's bracket, which a comparison rule turns into code that does not
    compile. The file writes its comparisons with blanks around them (``k < n``)."""
    i = _first_change(original, mutated)
    # the changed character, or the one before it (``>`` made ``>=``)
    at = [b for b in (i, i - 1) if 0 < b < len(original) and original[b] in "<>"]
    return bool(at) and (original[at[0] - 1].isalnum() or original[at[0] - 1] in "_:>")


def mutant_id(line: int, mutated: str) -> str:
    return hashlib.sha256(f"{line}\0{mutated}".encode()).hexdigest()[:12]


def all_mutants(lines: list[str]) -> list[tuple[int, str, str]]:
    """Every candidate mutant of the source, from universalmutator's rules for C++."""
    from universalmutator import mutator

    with contextlib.redirect_stdout(io.StringIO()):  # (it prints the rules it reads)
        raw = mutator.mutants_regexp(lines, ruleFiles=list(RULES), ignorePatterns=[])
    return candidates(lines, raw)


def sample(mutants: list, k: int | None, seed: int) -> list:
    if k is None or k >= len(mutants):
        return list(mutants)
    chosen = set(random.Random(seed).sample(range(len(mutants)), k))
    return [m for i, m in enumerate(mutants) if i in chosen]


# -- which tests: the wrappers' lines in the coverage map ------------------------------------------------------------

def wrapper_lines(source: str) -> dict[str, set[int]]:
    """Per family (:data:`FAMILY_WRAPPERS`), the body lines of its wrappers in rh_ddp/compiled.py."""
    tree = ast.parse(source)
    functions = {(None, n.name): n for n in tree.body if isinstance(n, ast.FunctionDef)}
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        functions.update({(cls.name, n.name): n for n in cls.body if isinstance(n, ast.FunctionDef)})
    out = {}
    for family, wrappers in FAMILY_WRAPPERS.items():
        lines = set()
        for cls, names in wrappers:
            for name in names:
                node = functions[(cls, name)]
                lines |= set(range(node.body[0].lineno, node.end_lineno + 1))
        out[family] = lines
    return out


def tests_for(test_map, family_set: set[str], by_family: dict[str, set[int]]) -> list[str]:
    """The tests that executed a wrapper line of any family in ``family_set`` (every family for :data:`ALL`), fastest
    first; :data:`IN_USE` first of all."""
    wanted = set(by_family) if ALL in family_set else family_set
    tests = test_map.tests_for_lines(WRAPPERS, set().union(*(by_family[f] for f in wanted)))
    return [IN_USE] + [t for t in tests if t != IN_USE]


# -- one mutant: build, install, test, restore -----------------------------------------------------------------------

def build(work: Path, log_file: Path) -> list[Path] | None:
    """Build the extension from the checkout's csrc/ into ``work`` (setup.py build_ext, the flags an install uses):
    the module file and its checksum record, or None where the compiler refused it (setup.py then builds nothing)."""
    lib, temp = work / "lib", work / "temp"
    shutil.rmtree(lib, ignore_errors=True)
    shutil.rmtree(temp, ignore_errors=True)
    with open(log_file, "w") as f:
        subprocess.run([sys.executable, "setup.py", "build_ext", "--build-lib", str(lib), "--build-temp", str(temp)],
                       cwd=REPO, stdout=f, stderr=subprocess.STDOUT)
    built = sorted((lib / "rh_ddp").glob("_contact_node*")) if (lib / "rh_ddp").is_dir() else []
    return built if any(p.suffix == ".so" for p in built) else None


def installed() -> list[Path]:
    return sorted((REPO / "rh_ddp").glob("_contact_node*"))


def install(files: list[Path]) -> None:
    for f in installed():
        f.unlink()
    for f in files:
        shutil.copy2(f, REPO / "rh_ddp" / f.name)


def run_tests(tests: list[str], work: Path, timeout: float) -> tuple[str, str | None]:
    """("killed" | "timeout" | "survived", the first failing test)."""
    from .mutation import first_failure, run_env, tests_command

    cmd = shlex.split(tests_command(tests, work / "tests.txt"))
    env = run_env(REPO, {"CI": "1"})
    try:  # (pytest itself, not a shell around it: a timeout kills the tests, which would go on running otherwise)
        done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", None
    if done.returncode == 0:
        return "survived", None
    return "killed", first_failure(done.stdout) or f"(exit {done.returncode})"


def diff(lines: list[str], line: int, mutated: str) -> str:
    new = lines[:line - 1] + [mutated] + lines[line:]
    return "".join(difflib.unified_diff(lines, new, SOURCE, SOURCE, n=1))


# -- the run ---------------------------------------------------------------------------------------------------------

def load_record(path: Path, digest: str) -> dict:
    if path.exists():
        record = json.loads(path.read_text())
        if record.get("source") == digest:
            return record
    return {"source": digest, "mutants": {}}


def save_record(path: Path, record: dict) -> None:
    tmp = path.with_suffix(".part")
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    tmp.replace(path)


def table(record: dict, lines: list[str]) -> str:
    """Per definition: mutants tested, killed (timeouts included), survived, not built; then the total."""
    defs = definitions(lines)
    rows: dict[str, list[int]] = {}
    for m in record["mutants"].values():
        row = rows.setdefault(enclosing(defs, m["line"]) or "?", [0, 0, 0, 0])
        row[{"killed": 0, "timeout": 0, "survived": 1, "not built": 2}[m["kind"]]] += 1
    out = [f"{'definition':32s} {'built':>5s} {'killed':>6s} {'survived':>8s} {'not built':>9s} {'score':>6s}"]
    total = [0, 0, 0]
    for name, (killed, survived, unbuilt, _) in sorted(rows.items(), key=lambda r: min(
            a for a, _, n in defs if n == r[0]) if r[0] != "?" else 0):
        built = killed + survived
        total = [total[0] + killed, total[1] + survived, total[2] + unbuilt]
        score = f"{killed / built:6.0%}" if built else f"{'—':>6s}"
        out.append(f"{name:32s} {built:5d} {killed:6d} {survived:8d} {unbuilt:9d} {score}")
    built = total[0] + total[1]
    out.append(f"{'total':32s} {built:5d} {total[0]:6d} {total[1]:8d} {total[2]:9d} "
               + (f"{total[0] / built:6.0%}" if built else f"{'—':>6s}"))
    return "\n".join(out)


def main(argv=None) -> int:
    # (imported here: the source functions above are tested loaded by path, without the benchmarks package)
    from .mutation import TestMap, check_checkout, in_killer_order, killers_first, record_coverage

    ap = argparse.ArgumentParser(prog="python -m benchmarks.mutation_cpp", description=__doc__.split("\n\n")[0])
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--sample", type=int, default=DEFAULT_SAMPLE, help="mutants tested (a fixed-seed sample)")
    group.add_argument("--full", action="store_true", help="test every mutant")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hours", type=float, default=None, help="stop after the mutant in progress once this many "
                                                              "hours have passed; the same command resumes")
    ap.add_argument("--timeout-factor", type=float, default=3.0)
    ap.add_argument("--out", type=Path, default=REPO / "rh-ddp-output" / "mutation")
    ap.add_argument("--map-marker", default=None, metavar="EXPR",
                    help="the coverage map over the tests pytest -m EXPR selects (as benchmarks.mutation's)")
    ap.add_argument("--map", type=Path, default=None, metavar="JSON",
                    help="a coverage map benchmarks.mutation recorded (its coverage-<hash>.json) of the same "
                         "rh_ddp/ and tests/, instead of recording one")
    ap.add_argument("--report", action="store_true", help="instead of a run: the table of the run in --out")
    args = ap.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    source_path = REPO / SOURCE
    original = source_path.read_text()
    lines = original.splitlines(keepends=True)
    digest = hashlib.sha256(original.encode()).hexdigest()[:16]
    record_path = out / "cpp.json"
    record = load_record(record_path, digest)
    if args.report:
        print(table(record, lines))
        return 0
    check_checkout(log, "csrc")
    if not installed():
        sys.exit("rh_ddp/ holds no built contact node to restore after each mutant: build it first "
                 "(pip install -e . or python setup.py build_ext --inplace)")
    map_tests = ["tests"] + (["-m", args.map_marker] if args.map_marker else [])
    work = Path(tempfile.mkdtemp(prefix="rh-ddp-mut-cpp-"))
    if build(work, work / "build.log") is None:
        text = (work / "build.log").read_text()[-2000:]
        shutil.rmtree(work, ignore_errors=True)
        sys.exit(f"the unmutated {SOURCE} does not build here (setup.py build_ext), so no mutant would:\n{text}")
    test_map = TestMap.load(args.map or record_coverage(REPO, out, map_tests, log=log))
    by_family = wrapper_lines((REPO / WRAPPERS).read_text())
    fams, defs = families(lines), definitions(lines)
    mutants = sample(all_mutants(lines), None if args.full else args.sample, args.seed)
    pending = [m for m in mutants if mutant_id(m[0], m[1]) not in record["mutants"]]
    log(f"{SOURCE}: {len(mutants)} mutants chosen ({'all' if args.full else f'seed {args.seed}'}), "
        f"{len(mutants) - len(pending)} already tested, {len(pending)} to go")
    deadline = time.time() + 3600.0 * args.hours if args.hours else float("inf")
    keep = work / "original"
    keep.mkdir()
    for f in installed():
        shutil.copy2(f, keep / f.name)
    originals = sorted(keep.iterdir())
    killers: list[str] = [m["killer"] for m in record["mutants"].values() if m.get("killer")][::-1]
    dropped: set[str] = set()
    verified: set[str] = set()
    t0, stopped = time.perf_counter(), False
    try:
        for i, (line, mutated, rule) in enumerate(pending):
            if time.time() > deadline:
                stopped = True
                break
            name = enclosing(defs, line)
            chosen = tests_for(test_map, fams[name], by_family)
            tests = [IN_USE] + in_killer_order(chosen[1:], killers)  # the in-use check first, whatever killed before
            t_mutant = time.perf_counter()
            source_path.write_text("".join(lines[:line - 1] + [mutated] + lines[line:]))
            try:
                built = build(work, work / "build.log")
            finally:
                source_path.write_text(original)
            killer = None
            if built is None:
                kind = "not built"
            else:
                while True:
                    tests = [t for t in tests if t not in dropped]
                    install(built)
                    try:
                        kind, killer = run_tests(tests, work, args.timeout_factor * test_map.seconds(
                            [t for t in tests if t in test_map.tests]) + 120.0)
                    finally:
                        install(originals)
                    if kind != "killed" or killer is None or "::" not in killer or killer in verified:
                        break
                    if run_tests([killer], work, 600.0)[0] == "survived":
                        verified.add(killer)
                        break
                    log(f"  {killer} fails on the unmutated node too: dropped, the mutant runs again")
                    dropped.add(killer)
                if killer and "::" in killer:
                    killers = killers_first(killers, killer)
            if source_path.read_text() != original:
                source_path.write_text(original)
                sys.exit(f"{SOURCE} was not restored after a mutant; restored it, stopping.")
            seconds = time.perf_counter() - t_mutant
            record["mutants"][mutant_id(line, mutated)] = {
                "line": line, "definition": name, "families": sorted(fams[name]), "rule": rule,
                "original": lines[line - 1], "mutated": mutated, "kind": kind, "killer": killer,
                "tests": len(tests), "seconds": round(seconds, 1)}
            save_record(record_path, record)
            log(f"  [{len(mutants) - len(pending) + i + 1}/{len(mutants)}] {kind:9s} {seconds:6.1f} s  "
                f"{SOURCE}:{line} in {name}  ({len(tests)} tests" + (f"; killed by {killer}" if killer else "") + ")")
    except KeyboardInterrupt:
        stopped = True
    finally:
        source_path.write_text(original)
        install(originals)
        shutil.rmtree(work, ignore_errors=True)
    text = (f"mutation testing of {SOURCE}, universalmutator's C++ rules, tests chosen by the wrappers' coverage, "
            f"{date.today().isoformat()}, {'every mutant' if args.full else f'a sample of {args.sample}, seed {args.seed}'}"
            f", {time.perf_counter() - t0:.0f} s this sitting{' (stopped)' if stopped else ''}\n"
            + table(record, lines))
    print(text)
    (out / "cpp-score.txt").write_text(text + "\n")
    survivors = [m for m in record["mutants"].values() if m["kind"] == "survived"]
    (out / "cpp-survivors.diff").write_text("".join(
        f"# {m['definition']} ({m['rule']})\n" + diff(lines, m["line"], m["mutated"]) for m in survivors))
    return 130 if stopped else 0


if __name__ == "__main__":
    sys.exit(main())
