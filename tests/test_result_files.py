"""Damaged result files: every way a file can be broken is one ResultFileError sentence naming the file and the
member, through the API and through ``rh-ddp show`` (exit status 2, no traceback, nothing written); valid files
still round-trip every field bit for bit."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from rh_ddp import (LinearStateConstraint, RhDdpError, SolverOptions, SolverStatus, StepConstraint,
                    double_integrator_problem, solve)
from rh_ddp.cli import main
from rh_ddp.io import ResultFileError, load_result, load_results, result_arrays, result_from_arrays, save_results
from rh_ddp.plan import load_plan_results, plan, show

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HS = "hs_ddp."  # the secondary result's member prefix in these files


# -- valid files -----------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def solved():
    """HS-DDP and RH-DDP on a 30-step double integrator with a step constraint (so both carry multipliers)."""
    base = double_integrator_problem(horizon=30, reset_step=20)
    problem = type(base)(base.x0, base.nodes, base.terminal_cost,
                         [StepConstraint(20, LinearStateConstraint([[1.0, 0.0]], [-0.3]))])
    rh = solve(problem, options=SolverOptions(max_iter=30))
    hs = solve(problem.nominal(),
               options=SolverOptions(max_iter=30))
    assert rh.multipliers and hs.multipliers and rh.history and hs.history
    return {"hs-ddp": hs, "rh-ddp": rh}


@pytest.fixture(scope="module")
def valid_file(solved, tmp_path_factory):
    return save_results(tmp_path_factory.mktemp("valid") / "both.npz", solved, {"kind": "test", "x": [1.0]},
                        primary="rh-ddp")


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    """A plan result file of the two-link walker, made quickly (40 steps, 2 iterations, a 3 x 3 grid)."""
    folder = tmp_path_factory.mktemp("plan")
    text = (EXAMPLES / "two_link_walker.toml").read_text()
    for old, new in (("horizon = 300", "horizon = 40"), ("max_iter = 200", "max_iter = 2"), ("grid = 21", "grid = 3")):
        assert text.count(old) == 1
        text = text.replace(old, new)
    (folder / "walker.toml").write_text(text)
    return Path(plan(folder / "walker.toml", folder / "walker.npz")["out"])


def _assert_same_result(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), f.name
        elif f.name == "multipliers":
            assert [m.dtype for m in x] == [m.dtype for m in y], f.name
            assert [m.tobytes() for m in x] == [m.tobytes() for m in y], f.name
        else:
            assert type(x) is type(y) and x == y, f.name


def test_every_field_round_trips_for_the_primary_and_the_secondary_result(solved, valid_file):
    back, metadata = load_results(valid_file)
    assert metadata == {"kind": "test", "x": [1.0]} and list(back) == ["hs-ddp", "rh-ddp"]
    for name, original in solved.items():
        _assert_same_result(original, back[name])
    _assert_same_result(solved["rh-ddp"], load_result(valid_file)[0])  # the primary under the plain names


def test_compressed_and_big_endian_files_are_read_too(solved, valid_file, tmp_path):
    members = _members(valid_file)
    members["xs.npy"] = _npy(solved["rh-ddp"].xs.astype(">f8"))
    path = _write(tmp_path / "compressed.npz", members, zipfile.ZIP_DEFLATED)
    back, _ = load_results(path)
    assert back["rh-ddp"].xs.dtype == np.float64 and back["rh-ddp"].xs.tobytes() == solved["rh-ddp"].xs.tobytes()
    _assert_same_result(solved["hs-ddp"], back["hs-ddp"])


def test_a_failed_solve_may_hold_infinite_costs_but_a_converged_one_may_not(solved, tmp_path):
    failed = dataclasses.replace(solved["rh-ddp"], status=SolverStatus.FAILED, worst_cost=math.inf,
                                 vertex_costs=np.full(2, math.inf), constraint_violation=math.inf)
    path = save_results(tmp_path / "failed.npz", {"r": failed})
    back = load_result(path)[0]
    assert back.status is SolverStatus.FAILED and back.worst_cost == math.inf and np.all(np.isinf(back.vertex_costs))
    converged = dataclasses.replace(failed, status=SolverStatus.CONVERGED)
    path = save_results(tmp_path / "converged.npz", {"r": converged})
    with pytest.raises(ResultFileError, match="member vertex_costs holds NaN or Inf") as e:
        load_result(path)
    _one_sentence(e, path, "vertex_costs")
    arrays = result_arrays(failed)  # NaN is refused even in a failed result's costs
    arrays["vertex_costs"] = np.array([np.nan, 1.0])
    with pytest.raises(ResultFileError, match="member vertex_costs holds NaN"):
        result_from_arrays(arrays, "arrays")


# -- damage ------------------------------------------------------------------------------------------------------------
def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def _write(path: Path, members: dict[str, bytes], compression=zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def _npy(array) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.asarray(array), allow_pickle=True)
    return buffer.getvalue()


def _header_claiming(shape, data: bytes = b"") -> bytes:
    """An .npy header declaring ``shape`` of float64 (10^13 numbers would be 72.8 TiB), followed by ``data``."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buffer.getvalue() + data


def _claiming(shape):
    """A damage: the member's header replaced by one declaring ``shape``, its data kept."""
    def replace(member: bytes) -> bytes:
        fp = io.BytesIO(member)
        assert np.lib.format.read_magic(fp) == (1, 0)
        np.lib.format.read_array_header_1_0(fp)
        return _header_claiming(shape, member[fp.tell():])
    return replace


def _array(members, name):
    return np.lib.format.read_array(io.BytesIO(members[name + ".npy"]))


def _set(name, value):
    """Replace member ``name`` by the array ``value(old array)``."""
    def mutate(members):
        members[name + ".npy"] = _npy(value(_array(members, name)))
    return mutate


def _raw(name, data):
    def mutate(members):
        members[name + ".npy"] = data(members[name + ".npy"]) if callable(data) else data
    return mutate


def _drop(name):
    def mutate(members):
        del members[name + ".npy"]
    return mutate


def _with_nan(a):
    a = a.copy()
    a.flat[3] = np.nan
    return a


def _with_inf(a):
    a = a.copy()
    a.flat[-1] = np.inf
    return a


# (id, damage to the members, the member the message must name, a phrase it must hold)
DAMAGED_MEMBERS = [
    ("10^13 numbers in xs", _raw("xs", _claiming((5 * 10**12, 2))), "xs", "72.8 TiB"),
    ("10^13 numbers, 1-d", _raw(HS + "vertex_costs", _header_claiming((10**13,))), HS + "vertex_costs", "declares"),
    ("header shorter than its data", _raw("us", _claiming((2, 1))), "us", "declares"),
    ("negative dimensions of the right size", _raw("xs", _claiming((-31, -2))), "xs", "negative dimension"),
    ("not an npy member", _raw("Ks", b"garbage"), "Ks", "no valid .npy header"),
    ("npy format 3.0", _raw("us", lambda b: b[:6] + b"\x03\x00" + b[8:]), "us", ".npy format version 3.0"),
    ("structured dtype", _set("vertices", lambda a: a.view([("d", "<f8")])), "vertices", "dtype [('d', '<f8')]"),
    ("0-d xs", _set("xs", lambda a: np.asarray(1.0)), "xs", "0-d array"),
    ("0-d Ks", _set(HS + "Ks", lambda a: np.asarray(0.0)), HS + "Ks", "0-d array"),
    ("scalar as a vector", _set("worst_cost", lambda a: np.array([float(a)])), "worst_cost",
     "is a 1-d array of shape (1,); a result file stores it as a 0-d array (a scalar)."),
    ("Ks one step too long", _set("Ks", lambda a: np.concatenate([a, a[:1]])), "Ks", "(n, nu, ndx)"),
    ("xs one state short", _set(HS + "xs", lambda a: a[:-1]), HS + "xs", "(n+1, nx)"),
    ("kappas transposed", _set("kappas", lambda a: a.T), "kappas", "(n, nu)"),
    ("vertex_xs of another v", _set("vertex_xs", lambda a: a[:1]), "vertex_xs", "(v, n+1, nx)"),
    ("vertex_costs too long", _set("vertex_costs", lambda a: np.append(a, 1.0)), "vertex_costs", "(v,)"),
    ("no vertices", _set(HS + "vertices", lambda a: a[:0]), HS + "vertices", "at least one vertex"),
    ("history columns of different lengths", _set("history_alpha", lambda a: a[:-1]), "history_alpha",
     "(iterations,)"),
    ("worst_vertex out of range", _set("worst_vertex", lambda a: np.asarray(7)), "worst_vertex", "not the index"),
    ("negative worst_vertex", _set("worst_vertex", lambda a: np.asarray(-1)), "worst_vertex",
     "is -1, not the index of one of the 2 vertices"),
    ("negative iterations", _set("iterations", lambda a: np.asarray(-1)), "iterations",
     "is -1; a count of iterations is not negative"),
    ("negative multiplier count", _set(HS + "multiplier_count", lambda a: np.asarray(-1)), HS + "multiplier_count",
     "is -1; a count of multipliers is not negative"),
    ("float32 xs", _set("xs", lambda a: a.astype(np.float32)), "xs", "dtype float32"),
    ("integer us", _set("us", lambda a: a.astype(np.int64)), "us", "dtype int64"),
    ("unicode vertices", _set("vertices", lambda a: a.astype(str)), "vertices", "dtype <U"),
    ("object Ks (a pickle)", _set(HS + "Ks", lambda a: a.astype(object)), HS + "Ks", "dtype object"),
    ("float iterations", _set("iterations", lambda a: np.asarray(3.0)), "iterations", "dtype float64"),
    ("integer status", _set("status", lambda a: np.asarray(1)), "status", "dtype int64"),
    ("float history flags", _set("history_accepted", lambda a: a.astype(float)), "history_accepted",
     "dtype float64"),
    ("unknown status", _set(HS + "status", lambda a: np.asarray("exploded")), HS + "status", "'exploded'"),
    ("NaN in xs", _set("xs", _with_nan), "xs", "NaN"),
    ("Inf in Ks", _set(HS + "Ks", _with_inf), HS + "Ks", "Inf"),
    ("NaN in vertex_xs", _set("vertex_xs", _with_nan), "vertex_xs", "NaN"),
    ("NaN in a multiplier", _set("multiplier_0", lambda a: a * np.nan), "multiplier_0", "NaN"),
    ("NaN in the history", _set("history_worst_cost", _with_nan), "history_worst_cost", "NaN"),
    ("malformed metadata JSON", _set("metadata_json", lambda a: np.asarray('{"kind": "test",')), "metadata_json",
     "not valid JSON"),
    ("metadata JSON of the wrong type", _set("metadata_json", lambda a: np.asarray("[1, 2]")), "metadata_json",
     "JSON list where a JSON object"),
    ("deeply nested metadata", _set("metadata_json", lambda a: np.asarray("[" * 100_000)), "metadata_json",
     "not valid JSON"),
    ("names JSON of the wrong type", _set("result_names_json", lambda a: np.asarray('"rh-ddp"')),
     "result_names_json", "JSON str"),
    ("names not a list of strings", _set("result_names_json", lambda a: np.asarray('{"primary": "rh-ddp", '
                                                                                   '"names": [1, 2]}')),
     "result_names_json", "list of strings"),
    ("primary not among the names", _set("result_names_json", lambda a: np.asarray('{"primary": "x", '
                                                                                   '"names": ["hs-ddp", "rh-ddp"]}')),
     "result_names_json", "not one of its names"),
    ("metadata_json missing", _drop("metadata_json"), "metadata_json", "is missing"),
    ("result_names_json missing", _drop("result_names_json"), "result_names_json", "is missing"),
    ("xs missing", _drop("xs"), "xs", "is missing"),
    ("secondary us missing", _drop(HS + "us"), HS + "us", "is missing"),
    ("a history column missing", _drop("history_step"), "history_step", "is missing"),
    ("a multiplier missing", _drop(HS + "multiplier_0"), HS + "multiplier_0", "is missing"),
    ("more multipliers counted than stored", _set("multiplier_count", lambda a: np.asarray(int(a) + 1)),
     f"multiplier_{1}", "is missing"),
    ("penalty missing", _drop("penalty"), "penalty", "is missing"),
    ("format_version missing", _drop("format_version"), "format_version", "reads format version 1"),
    ("a newer format_version", _set("format_version", lambda a: np.asarray(2)), "format_version",
     "reads result files of format version 1 (the file was written by a newer rh-ddp"),
    ("format_version 0", _set("format_version", lambda a: np.asarray(0)), "format_version", "format version 1."),
    ("format_version as text", _set("format_version", lambda a: np.asarray("1")), "format_version", "dtype <U1"),
]


def _one_sentence(excinfo, path, member=None):
    text = str(excinfo.value)
    assert isinstance(excinfo.value, RhDdpError)
    assert "\n" not in text and text.endswith(".") and len(text) < 400, text
    assert str(path) in text, text
    if member is not None:
        assert f"member {member}" in text, text


@pytest.mark.parametrize("damage, member, phrase", [case[1:] for case in DAMAGED_MEMBERS],
                         ids=[case[0] for case in DAMAGED_MEMBERS])
def test_a_damaged_member_is_named(valid_file, tmp_path, damage, member, phrase):
    members = _members(valid_file)
    damage(members)
    path = _write(tmp_path / "damaged.npz", members)
    with pytest.raises(ResultFileError) as e:
        load_results(path)
    _one_sentence(e, path, member)
    assert phrase in str(e.value), str(e.value)


@pytest.mark.parametrize("damage, member", [
    (_set("xs", lambda a: np.asarray(1.0)), "xs"),
    (_drop("metadata_json"), "metadata_json"),
    (_set("status", lambda a: np.asarray("exploded")), "status"),
    (_drop("format_version"), "format_version"),
], ids=["0-d xs", "metadata_json missing", "unknown status", "no format_version"])
def test_load_result_names_the_member_too(valid_file, tmp_path, damage, member):
    members = _members(valid_file)
    damage(members)
    path = _write(tmp_path / "damaged.npz", members)
    with pytest.raises(ResultFileError) as e:
        load_result(path)
    _one_sentence(e, path, member)


def test_only_the_members_needed_are_read(valid_file, tmp_path):
    members = _members(valid_file)
    members["unrelated.npy"] = b"anything at all"
    members["hs_ddp.xs.npy"] = b"garbage"  # the secondary result: load_result never reads it
    path = _write(tmp_path / "extra.npz", members)
    assert load_result(path)[0].xs.shape == (31, 2)
    with pytest.raises(ResultFileError, match="member hs_ddp.xs has no valid .npy header"):
        load_results(path)


NOT_A_ZIP = r"is not an rh-ddp result file \(not a zip archive / truncated\)\.$"


def _truncated(data):
    return data[:len(data) // 2]


@pytest.mark.parametrize("content", [
    _truncated, lambda data: data[:-10], lambda data: data[:30], lambda data: b"",
    lambda data: np.random.default_rng(0).bytes(4096)
], ids=["half", "all but the last 10 bytes", "30 bytes", "empty", "random bytes"])
def test_not_a_zip_archive(valid_file, tmp_path, content):
    path = tmp_path / "bad.npz"
    path.write_bytes(content(valid_file.read_bytes()))
    for load in (load_result, load_results, load_plan_results):
        with pytest.raises(ResultFileError, match=NOT_A_ZIP) as e:
            load(path)
        _one_sentence(e, path)


def test_member_data_damaged_in_place_is_caught_by_its_crc(valid_file, tmp_path):
    data = bytearray(valid_file.read_bytes())
    member = _members(valid_file)["vertex_xs.npy"]
    start = bytes(data).find(member)
    assert start > 0
    data[start + len(member) - 1] ^= 0xFF  # the last byte of the array: its header still parses
    path = tmp_path / "flipped.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(ResultFileError, match="member vertex_xs is damaged") as e:
        load_results(path)
    _one_sentence(e, path, "vertex_xs")


def test_a_zip_directory_claiming_more_than_the_file_holds_is_refused_before_reading(valid_file, tmp_path):
    data = bytearray(valid_file.read_bytes())
    with zipfile.ZipFile(valid_file) as archive:
        entry = archive.start_dir  # the central directory: one 46-byte record (+ name, extra, comment) a member
        for info in archive.infolist():
            if info.filename == "vertex_xs.npy":
                break
            entry += 46 + len(info.filename.encode()) + len(info.extra) + len(info.comment)
    assert data[entry:entry + 4] == b"PK\x01\x02"
    struct.pack_into("<II", data, entry + 20, 2**32 - 16, 2**32 - 16)  # compressed and uncompressed: ~4 GiB
    path = tmp_path / "lying.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(ResultFileError, match="member vertex_xs claims 4.0 GiB .* more than the file can hold") as e:
        load_results(path)
    _one_sentence(e, path, "vertex_xs")


def _claiming_uncompressed(path: Path, name: str, size) -> Path:
    """``path`` with the central directory's uncompressed size of member ``name`` set to ``size(compress_size)``."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        entry = archive.start_dir
        for info in archive.infolist():
            if info.filename == name:
                break
            entry += 46 + len(info.filename.encode()) + len(info.extra) + len(info.comment)
    assert data[entry:entry + 4] == b"PK\x01\x02"
    struct.pack_into("<I", data, entry + 24, size(info.compress_size))
    path.write_bytes(bytes(data))
    return path


def test_a_deflated_member_may_claim_deflates_largest_ratio_1032_but_no_more(valid_file, tmp_path):
    """Deflate expands at most 1032:1 (a 258-byte match per 2 bits): a deflated member claiming one byte more than
    1032 times its compressed size is refused from the zip directory, before it is read; one claiming exactly that
    passes the directory check and is refused by its .npy header (which declares less)."""
    deflated = _write(tmp_path / "deflated.npz", _members(valid_file), zipfile.ZIP_DEFLATED)
    over = _claiming_uncompressed(deflated, "vertex_xs.npy", lambda c: 1032 * c + 1)
    with pytest.raises(ResultFileError, match="member vertex_xs claims .* more than the file can hold") as e:
        load_results(over)
    _one_sentence(e, over, "vertex_xs")
    deflated = _write(tmp_path / "deflated.npz", _members(valid_file), zipfile.ZIP_DEFLATED)
    at = _claiming_uncompressed(deflated, "vertex_xs.npy", lambda c: 1032 * c)
    with pytest.raises(ResultFileError, match="member vertex_xs declares shape") as e:
        load_results(at)
    _one_sentence(e, at, "vertex_xs")


def test_members_compressed_by_other_methods_are_refused(valid_file, tmp_path):
    path = _write(tmp_path / "bzip2.npz", _members(valid_file), zipfile.ZIP_BZIP2)
    with pytest.raises(ResultFileError, match="member format_version is compressed with zip method 12") as e:
        load_results(path)
    _one_sentence(e, path, "format_version")


def test_result_from_arrays_checks_arrays_in_memory(solved):
    arrays = result_arrays(solved["rh-ddp"], "p.")
    _assert_same_result(solved["rh-ddp"], result_from_arrays(arrays, "mine", "p."))
    arrays["p.us"] = arrays["p.us"][:, 0]
    with pytest.raises(ResultFileError, match=r"^mine: member p.us is a 1-d array"):
        result_from_arrays(arrays, "mine", "p.")


# -- rh-ddp show ----------------------------------------------------------------------------------------------------
def _damaged_plan(plan_file, tmp_path, damage) -> Path:
    members = _members(plan_file)
    damage(members)
    return _write(tmp_path / "damaged.npz", members)


def _stored_config(edit):
    def mutate(members):
        metadata = json.loads(str(_array(members, "metadata_json")))
        edit(metadata)
        members["metadata_json.npy"] = _npy(np.asarray(json.dumps(metadata)))
    return mutate


SHOW_CASES = [
    ("truncated", None, "not a zip archive / truncated"),
    ("10^13 numbers in xs", _raw("xs", _claiming((10**12, 10))), "member xs declares"),
    ("NaN in xs", _set("xs", _with_nan), "member xs holds NaN"),
    ("NaN in the HS-DDP gains", _set(HS + "Ks", _with_nan), "member hs_ddp.Ks holds NaN"),
    ("metadata_json missing", _drop("metadata_json"), "member metadata_json is missing"),
    ("wrong dtype", _set("us", lambda a: a.astype(np.float32)), "member us has dtype float32"),
    ("malformed JSON", _set("metadata_json", lambda a: np.asarray("{")), "member metadata_json is not valid JSON"),
    ("no config text", _stored_config(lambda m: m["config"].update(text=7)), "does not hold the config"),
    ("a config the policy does not fit", _stored_config(
        lambda m: m["config"].update(text=m["config"]["text"].replace("horizon = 40", "horizon = 41"))),
     "member hs_ddp.xs of the hs-ddp policy has shape (41, 8), but the problem its stored config builds now needs"),
]


@pytest.mark.parametrize("damage, phrase", [case[1:] for case in SHOW_CASES], ids=[case[0] for case in SHOW_CASES])
def test_show_refuses_a_damaged_file_in_one_line(plan_file, tmp_path, capsys, damage, phrase):
    if damage is None:
        path = tmp_path / "damaged.npz"
        path.write_bytes(_truncated(plan_file.read_bytes()))
    else:
        path = _damaged_plan(plan_file, tmp_path, damage)
    html = tmp_path / "out.html"
    assert main(["show", str(path), "--html", str(html)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    assert captured.err.count("\n") == 1 and captured.err.startswith("rh-ddp: error: "), captured.err
    assert str(path) in captured.err and phrase in captured.err, captured.err
    assert not html.exists()


def test_show_of_a_valid_plan_file_still_works(plan_file, tmp_path):
    results, metadata = load_plan_results(plan_file)
    assert set(results) == {"hs-ddp", "rh-ddp"} and metadata["kind"] == "rh-ddp plan"
    assert show(plan_file, html=tmp_path / "ok.html")["html"] == str(tmp_path / "ok.html")


def test_show_from_a_real_process_refuses_a_claim_of_10_13_numbers(plan_file, tmp_path):
    path = _damaged_plan(plan_file, tmp_path, _raw("vertex_xs", _claiming((10**13, 1, 1))))
    html = tmp_path / "out.html"
    proc = subprocess.run([sys.executable, "-P", "-m", "rh_ddp.cli", "show", str(path), "--html", str(html)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "member vertex_xs declares shape (10000000000000, 1, 1)" in proc.stderr, \
        proc.stderr
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr and not html.exists()
