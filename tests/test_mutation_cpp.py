"""The compiled node's mutation run (benchmarks/mutation_cpp.py): how it splits the C++ file into definitions, which
part of rh_ddp/compiled.py reaches each (and so which tests a mutant runs), and which mutants it leaves out, on a
small source written here whose answers are known, and on csrc/contact_node.cpp itself."""

from __future__ import annotations

import re
from pathlib import Path

from benchmark_loader import load_benchmark

mc = load_benchmark("mutation_cpp")
ROOT = Path(__file__).resolve().parents[1]

TOY = '''\
// a comment { with a brace
#include <vector>

namespace {

using Vec = std::vector<double>;

struct Node {
  double x = 0;  // } a brace in a comment
  void forward();
};

/* a block comment
   with { braces } */
void Node::forward() {
  const char *s = "{ in a string";
  x += 1;
}

double helper(double a) { return 2 * a; }

template <typename N>
PyObject *step(N &n) {
  n.forward();
  return nullptr;
}

double twice(Node &n) {
  return helper(n.x);
}

PyMethodDef methods[] = {
    {"step", step<Node>},
    {nullptr, nullptr}};

}  // namespace

PyMODINIT_FUNC PyInit_toy() {
  return nullptr;
}
'''


def _lines(text: str) -> list[str]:
    return text.splitlines(keepends=True)


def _line(text: str, fragment: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if fragment in line)


def test_the_definitions_are_the_top_level_ones_with_braces_in_comments_and_strings_ignored():
    found = mc.definitions(_lines(TOY))
    assert [name for _, _, name in found] == ["Vec", "Node", "Node::forward", "helper", "step", "twice", "methods",
                                              "PyInit_toy"]
    spans = {name: (a, b) for a, b, name in found}
    assert spans["Node"] == (_line(TOY, "struct Node"), _line(TOY, "};"))
    assert spans["Node::forward"] == (_line(TOY, "void Node::forward"), _line(TOY, "x += 1") + 1)
    assert spans["step"][0] == _line(TOY, "template <typename N>")  # the template header belongs to it
    assert spans["methods"] == (_line(TOY, "PyMethodDef methods"), _line(TOY, "{nullptr, nullptr}};"))
    assert spans["PyInit_toy"][1] == len(TOY.splitlines())
    assert mc.enclosing(found, _line(TOY, "namespace {")) is None
    assert mc.enclosing(found, _line(TOY, "n.forward();")) == "step"


def test_a_definitions_family_is_its_own_else_its_users_else_every_family():
    fams = mc.families(_lines(TOY))
    assert fams["Node"] == {"node"} and fams["Node::forward"] == {"node"}
    assert fams["helper"] == {"all"}  # its one user, twice, is named nowhere: every family
    assert fams["step"] == {"all"}  # named in the method table only
    assert fams["methods"] == {"all"} and fams["PyInit_toy"] == {"all"}
    source = TOY.replace("double twice(Node &n)", "double frame_translations(Node &n)")
    fams = mc.families(_lines(source))
    assert fams["helper"] == {"frame_translations"}  # its user's family


def test_the_candidates_leave_out_comments_preprocessor_lines_outside_code_insertions_and_repeats():
    lines = _lines(TOY)
    x = _line(TOY, "x += 1")
    raw = [
        (x, "  x -= 1;\n", ("+= ==> -=", "u:1")),
        (x, "  x -= 1;\n", ("+= ==> -=", "u:2")),  # the same mutant from another rule
        (x, "  x += 1;\n  break;\n", (r"(^\s*)(\S+.*)\n ==> \1\2\n\1break;\n", "u:3")),
        (x, "  x += 1;\n  continue;\n", (r"(^\s*)(\S+.*)\n ==> \1\2\n\1continue;\n", "u:4")),
        (x, lines[x - 1], ("identity", "u:5")),
        (_line(TOY, "a comment {"), "// b comment {\n", ("a ==> b", "u:6")),
        (_line(TOY, "#include"), "#include <list>\n", ("vector ==> list", "u:7")),
        (_line(TOY, "with { braces }"), "   with { braces ]\n", ("} ==> ]", "u:8")),
        (_line(TOY, "namespace {"), "namespace {{\n", ("{ ==> {{", "u:9")),
        (_line(TOY, "return 2 * a"), "double helper(double a) { return 2 + a; }\n", ("* ==> +", "u:10")),
        (_line(TOY, "using Vec"), "using Vec = std::vector>double>;\n", ("< ==> >", "u:11")),  # a bracket
        (x, "  /*x += 1;*/\n", (r"(^\s*)(\S+[^{}]+.*)\n ==> \1/*\2*/\n", "u:12")),  # a whole statement
        (_line(TOY, "PyObject *step(N &n)"), "/*PyObject *step(N &n) {*/\n",
         (r"(^\s*)(\S+[^{}]+.*)\n ==> \1/*\2*/\n", "u:13")),  # a definition's first line
    ]
    assert mc.candidates(lines, raw) == sorted([
        (x, "  x -= 1;\n", "+= ==> -="),
        (x, "  /*x += 1;*/\n", r"(^\s*)(\S+[^{}]+.*)\n ==> \1/*\2*/\n"),
        (_line(TOY, "return 2 * a"), "double helper(double a) { return 2 + a; }\n", "* ==> +"),
    ])


def test_a_template_bracket_is_told_from_a_comparison_by_the_blank_before_it():
    assert mc.template_bracket("std::vector<int> a;\n", "std::vector>int> a;\n")
    assert mc.template_bracket("Eigen::Map<Eigen::VectorXd> v(o);\n", "Eigen::Map<Eigen::VectorXd<= v(o);\n")
    assert mc.template_bracket("f(step<Node>);\n", "f(step<Node>=);\n")
    assert not mc.template_bracket("if (k < n) x;\n", "if (k >= n) x;\n")
    assert not mc.template_bracket("if (a > 2) x;\n", "if (a < 2) x;\n")
    assert not mc.template_bracket("p->q = 1;\n", "p->q = 2;\n")  # the change is not a bracket


def test_a_number_inside_a_name_is_told_from_a_number():
    assert mc.identifier_digit("f(n.D0, x);\n", "f(n.D(0+1), x);\n")
    assert mc.identifier_digit("f(n.D10, x);\n", "f(n.D1(0+1), x);\n")  # the change on a later digit
    assert not mc.identifier_digit("a = 3 * b;\n", "a = (3+1) * b;\n")
    assert not mc.identifier_digit("x(2);\n", "x(-1);\n")
    assert not mc.identifier_digit("v[i + 1];\n", "v[i + 0];\n")


def test_the_node_source_every_code_line_in_a_definition_and_the_families_as_the_wrappers_reach_them():
    lines = (ROOT / mc.SOURCE).read_text().splitlines(keepends=True)
    defs = mc.definitions(lines)
    in_comment = False
    for no, raw in enumerate(lines, 1):
        code, in_comment = mc.code_only(raw.rstrip("\n"), in_comment)
        code = code.strip()
        if code and not code.startswith("#") and not code.startswith("namespace") and code != "}":
            assert mc.enclosing(defs, no) is not None, f"{mc.SOURCE}:{no} is in no definition: {raw!r}"
    fams = mc.families(lines)
    assert fams["RowsNode::impact"] == {"impact"} and fams["rows_impact"] == {"impact"}
    assert fams["RowsNode::forward"] == {"rows"} and fams["Node::forward"] == {"node"}
    assert fams["state_integrate"] == {"state_integrate"}
    assert fams["closed_loop"] == {"all"} and fams["PyInit__contact_node"] == {"all"}
    # every entry point of the method table is a definition of the file
    table = "".join("".join(lines[a - 1:b]) for a, b, name in defs if name == "methods")
    names = {name for _, _, name in defs}
    for entry in ("make", "make_rows", "make_impact", "step", "jacobians", "forces_along", "jacobians_along",
                  "closed_loop", "rows_impact", "frame_translations", "state_difference", "state_integrate",
                  "quadratic_state_derivatives"):
        assert re.search(rf"[(,]\s*(fast\()?{entry}\b", table) and entry in names, entry


def test_each_familys_wrapper_lines_are_the_bodies_of_its_wrappers_in_compiled_py():
    source = (ROOT / mc.WRAPPERS).read_text()
    by_family = mc.wrapper_lines(source)
    assert set(by_family) == set(mc.FAMILY_WRAPPERS)
    text = source.splitlines()
    for family, lines in by_family.items():
        assert lines, family
        assert not any(text[i - 1].lstrip().startswith("def ") for i in lines), family  # bodies, not def lines
    assert any("module.make_impact" in text[i - 1] for i in by_family["impact"])
    assert any("module.make_rows" in text[i - 1] for i in by_family["rows"])
    assert not any("module.make_rows" in text[i - 1] for i in by_family["node"])
    assert any('_function("state_integrate")' in text[i - 1] for i in by_family["state_integrate"])


class _Map:
    """What tests_for reads of benchmarks.mutation.TestMap: the tests that executed some of a file's lines."""

    def __init__(self, executed: dict[int, list[str]]):
        self.executed = executed

    def tests_for_lines(self, file, lines):
        assert file == mc.WRAPPERS
        return sorted({t for line in lines for t in self.executed.get(line, [])})


def test_a_mutants_tests_are_its_families_wrappers_tests_after_the_in_use_check():
    by_family = {"node": {10, 11}, "rows": {20}, "impact": {30}}
    test_map = _Map({10: ["t::a"], 11: ["t::b"], 20: ["t::c"], 30: ["t::d"], 40: ["t::e"]})
    assert mc.tests_for(test_map, {"node"}, by_family) == [mc.IN_USE, "t::a", "t::b"]
    assert mc.tests_for(test_map, {"rows", "impact"}, by_family) == [mc.IN_USE, "t::c", "t::d"]
    assert mc.tests_for(test_map, {"all"}, by_family) == [mc.IN_USE, "t::a", "t::b", "t::c", "t::d"]


def test_a_mutant_is_known_by_its_line_and_text_and_the_sample_is_fixed_by_its_seed():
    assert mc.mutant_id(3, "x") == mc.mutant_id(3, "x") != mc.mutant_id(4, "x") != mc.mutant_id(3, "y")
    items = list(range(100))
    assert mc.sample(items, 10, 0) == mc.sample(items, 10, 0) != mc.sample(items, 10, 1)
    assert mc.sample(items, 10, 0) == sorted(mc.sample(items, 10, 0)) and len(mc.sample(items, 10, 0)) == 10
    assert mc.sample(items, None, 0) == items and mc.sample(items, 200, 0) == items
