"""The mutation run's choice of tests (benchmarks/mutation.py): for a mutated line, the tests that executed it in a
run under coverage, on a small project made here, whose tests and lines are known: the test that calls a function
is chosen for its line and an unrelated test is not; a line a shared fixture executed goes to every test that
reads the fixture; a test that failed is never chosen; module-level lines and lines no test runs fall back to the
module's tests; the map is recorded once per source tree."""

from __future__ import annotations

import subprocess

import pytest

from benchmark_loader import load_benchmark

CALC = '''\
LIMIT = 3


def double(x):
    return 2 * x


def total(values):
    return sum(
        v + 1
        for v in values)


def unused(x):
    return x - 1


def halve(x):
    return x / 2


def quarter(x):
    return x / 4
'''

TESTS = '''\
import pytest

from toypkg import calc


@pytest.fixture(scope="module")
def built():
    return calc.total([1, 2])


def test_double():
    assert calc.double(2) == 4


def test_unrelated():
    assert 1 + 1 == 2


def test_reads_built(built):
    assert built == 5


def test_also_reads_built(built):
    assert built > 0


def test_fails():
    assert calc.double(1) == 3


def _in_a_subprocess(code):
    import subprocess, sys
    done = subprocess.run([sys.executable, "-c", "from toypkg import calc; print(" + code + ")"],
                          capture_output=True, text=True)
    return done.stdout.strip()


@pytest.fixture(scope="module")
def quartered():
    return _in_a_subprocess("calc.quarter(8)")


def test_halves_in_a_subprocess():
    assert _in_a_subprocess("calc.halve(8)") == "4.0"


def test_reads_quartered(quartered):
    assert quartered == "2.0"
'''


def _runner():
    return load_benchmark("mutation")


def _line(text: str, snippet: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if snippet in line)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    pytest.importorskip("pytest_cov")
    root = tmp_path_factory.mktemp("toy")
    (root / "toypkg").mkdir()
    (root / "toypkg" / "__init__.py").write_text("")
    (root / "toypkg" / "calc.py").write_text(CALC)
    (root / "tests").mkdir()
    (root / "tests" / "test_toy.py").write_text(TESTS)
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    runner = _runner()
    out = root / "out"
    path = runner.record_coverage(root, out, tests="tests", package="toypkg", log=lambda msg: None)
    return runner, root, out, path, runner.TestMap.load(path, root)


def test_the_test_that_calls_a_function_is_chosen_for_its_line_and_an_unrelated_one_is_not(toy):
    runner, root, out, path, test_map = toy
    chosen, why = test_map.tests_for_line("toypkg/calc.py", _line(CALC, "return 2 * x"))
    assert why == "line"
    assert "tests/test_toy.py::test_double" in chosen
    assert "tests/test_toy.py::test_unrelated" not in chosen
    assert "tests/test_toy.py::test_fails" not in chosen  # it executes the line, but fails unmutated
    assert test_map.tests["tests/test_toy.py::test_fails"]["passed"] is False


def test_a_line_a_shared_fixture_ran_goes_to_every_test_that_reads_it(toy):
    runner, root, out, path, test_map = toy
    # the mutated line is a continuation line of a statement: coverage records the statement's first line
    chosen, why = test_map.tests_for_line("toypkg/calc.py", _line(CALC, "v + 1"))
    assert why == "line"
    assert set(chosen) == {"tests/test_toy.py::test_reads_built", "tests/test_toy.py::test_also_reads_built"}


def test_module_level_and_unexecuted_lines_fall_back_to_the_modules_tests(toy):
    runner, root, out, path, test_map = toy
    module_tests = test_map.module_tests("toypkg/calc.py")
    assert set(module_tests) == {"tests/test_toy.py::test_double", "tests/test_toy.py::test_reads_built",
                                 "tests/test_toy.py::test_also_reads_built", "tests/test_toy.py::test_halves_in_a_subprocess",
                                 "tests/test_toy.py::test_reads_quartered"}
    assert test_map.tests_for_line("toypkg/calc.py", _line(CALC, "LIMIT = 3")) == (module_tests, "import")
    assert test_map.tests_for_line("toypkg/calc.py", _line(CALC, "return x - 1")) == (module_tests, "uncovered")


def test_a_line_run_only_in_a_tests_subprocess_goes_to_that_test(toy):
    """coverage's patch = subprocess measures the Python subprocesses a test starts, each under the test's context
    (its call's, or its fixture's setup, which every test reading the fixture shares); their imports of the module
    do not make its import-time lines any test's own."""
    runner, root, out, path, test_map = toy
    assert test_map.tests_for_line("toypkg/calc.py", _line(CALC, "return x / 2")) == (
        ["tests/test_toy.py::test_halves_in_a_subprocess"], "line")
    assert test_map.tests_for_line("toypkg/calc.py", _line(CALC, "return x / 4")) == (
        ["tests/test_toy.py::test_reads_quartered"], "line")
    chosen, why = test_map.tests_for_line("toypkg/calc.py", _line(CALC, "def halve"))
    assert why == "import" and set(chosen) == set(test_map.module_tests("toypkg/calc.py"))


def test_the_map_is_recorded_once_per_source_tree(toy):
    runner, root, out, path, test_map = toy
    assert path.name == f"coverage-{runner.tree_hash(root)}.json"
    assert runner.record_coverage(root, out, tests="tests", package="toypkg", log=lambda msg: None) == path
    (root / "tests" / "test_toy.py").write_text(TESTS + "\n\ndef test_new():\n    pass\n")
    try:
        assert runner.tree_hash(root) != path.name.removeprefix("coverage-").removesuffix(".json")
    finally:
        (root / "tests" / "test_toy.py").write_text(TESTS)
    assert runner.tree_hash(root) == path.name.removeprefix("coverage-").removesuffix(".json")


def test_the_lines_of_compiled_functions_and_of_multi_line_statements():
    runner = _runner()
    source = "import numba\n\n\n@numba.njit(cache=True)\ndef f(x):\n    y = x + 1\n    return y\n\n\ndef g(x):\n" \
             "    return (x +\n            1)\n"
    assert runner.compiled_lines(source) == {6, 7}
    assert runner.statement_lines(source)[12] == 11 and runner.statement_lines(source)[6] == 6
    assert "kernels" in runner.all_modules() and "sim.model" in runner.all_modules()
    assert runner.module_file("sim.model") == "rh_ddp/sim/model.py"


def test_the_tests_that_killed_a_modules_mutants_run_first_and_nothing_else_changes():
    """A mutant runs the same tests with those that killed an earlier mutant of its module first, the latest killer
    first, then the others in their given (fastest-first) order; a killer that does not execute the line is not
    added."""
    runner = _runner()
    killers = runner.killers_first([], "t::a")
    killers = runner.killers_first(killers, "t::b")
    killers = runner.killers_first(killers, "t::a")
    assert killers == ["t::a", "t::b"]
    tests = ["t::fast", "t::b", "t::slow", "t::a"]
    assert runner.in_killer_order(tests, killers + ["t::elsewhere"]) == ["t::a", "t::b", "t::fast", "t::slow"]
    assert runner.in_killer_order(tests, []) == tests
    assert sorted(runner.in_killer_order(tests, ["t::b"])) == sorted(tests)
