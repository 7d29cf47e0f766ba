"""rh_ddp.outputs: every output path is checked before any work, files are staged and published together or not at
all, an existing name (even a dangling symbolic link) is never replaced without force, no-overwrite publishing is
atomic, and an OSError while writing is one sentence that leaves nothing behind."""

from __future__ import annotations

import errno
import os
import threading

import numpy as np
import pytest

from rh_ddp import RhDdpError, io
from rh_ddp.io import ResultFileError, load_result, save_result
from rh_ddp.outputs import (OutputError, OutputFolderMissing, StagedOutputs, check_folder, check_output,
                            write_atomically)
from rh_ddp.double_integrator import double_integrator_problem
from rh_ddp.solver import SolverOptions, solve


def _one_sentence(excinfo):
    text = str(excinfo.value)
    assert "\n" not in text and text.endswith(".") and len(text) < 400, text
    assert isinstance(excinfo.value, RhDdpError)


def _names(folder) -> set[str]:
    return {p.name for p in folder.iterdir()}


def _write(data: bytes):
    return lambda handle: handle.write(data)


@pytest.fixture(scope="module")
def result():
    return solve(double_integrator_problem(robust=False), options=SolverOptions(max_iter=3))


# -- checked before any work ------------------------------------------------------------------------------------
def test_a_path_under_a_regular_file_is_one_sentence(tmp_path):
    (tmp_path / "plain").write_text("x")
    for path in (tmp_path / "plain" / "r.npz", tmp_path / "plain" / "sub" / "r.npz"):
        with pytest.raises(OutputError, match=r"plain is not a directory") as e:
            check_output(path, what="result file")
        _one_sentence(e)
        with pytest.raises(OutputError, match=r"plain is not a directory"):
            check_output(path, what="figure", create_folder=True)
    with pytest.raises(OutputError, match="exists and is not a directory") as e:
        check_folder(tmp_path / "plain")
    _one_sentence(e)
    with pytest.raises(OutputError, match="is a folder; give a file name") as e:
        check_output(tmp_path)
    _one_sentence(e)
    with pytest.raises(OutputFolderMissing, match="does not exist") as e:  # also a FileNotFoundError
        check_output(tmp_path / "missing" / "r.npz")
    _one_sentence(e)
    assert check_output(tmp_path / "missing" / "r.png", create_folder=True) == tmp_path / "missing" / "r.png"
    assert check_folder(tmp_path / "missing" / "deeper") == tmp_path / "missing" / "deeper"
    assert _names(tmp_path) == {"plain"}  # checking writes nothing (the probe file is gone)


@pytest.mark.parametrize("folder", ["/proc", "/sys"])
def test_a_folder_that_cannot_be_written_is_refused_even_for_root(folder):
    if not os.path.isdir(folder):
        pytest.skip(f"no {folder} here")
    with pytest.raises(OutputError, match="is not writable") as e:
        check_output(os.path.join(folder, "r.npz"), what="result file")
    _one_sentence(e)
    with pytest.raises(OutputError, match="is not writable"):
        check_folder(os.path.join(folder, "figures"))


def test_a_read_only_file_system_is_refused(tmp_path, monkeypatch):
    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr("rh_ddp.outputs.tempfile.mkstemp", read_only)
    with pytest.raises(OutputError, match="Read-only file system") as e:
        check_output(tmp_path / "r.npz", what="result file")
    _one_sentence(e)


# -- the overwrite rule -----------------------------------------------------------------------------------------
def test_a_dangling_symlink_is_refused_without_force_and_replaced_itself_with_force(tmp_path):
    link = tmp_path / "r.npz"
    link.symlink_to(tmp_path / "nowhere.npz")
    with pytest.raises(OutputError, match="already exists") as e:
        write_atomically(link, _write(b"new"), what="result file")
    _one_sentence(e)
    assert link.is_symlink() and not (tmp_path / "nowhere.npz").exists()
    write_atomically(link, _write(b"new"), force=True)
    assert not link.is_symlink() and link.read_bytes() == b"new"  # the link was replaced ...
    assert not (tmp_path / "nowhere.npz").exists()  # ... not the file it named
    assert _names(tmp_path) == {"r.npz"}


def test_a_symlink_to_a_file_is_not_followed(tmp_path):
    target = tmp_path / "precious.npz"
    target.write_bytes(b"precious")
    link = tmp_path / "r.npz"
    link.symlink_to(target)
    with pytest.raises(OutputError, match="already exists"):
        write_atomically(link, _write(b"new"))
    write_atomically(link, _write(b"new"), force=True)
    assert target.read_bytes() == b"precious" and link.read_bytes() == b"new" and not link.is_symlink()


def test_what_is_not_a_regular_file_is_never_replaced(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file") as e:
        write_atomically(fifo, _write(b"x"), force=True)
    _one_sentence(e)
    assert _names(tmp_path) == {"pipe"}


def test_no_overwrite_publish_is_atomic_exactly_one_of_two_writers_wins(tmp_path):
    """Both writers pass the check and stage their file before either publishes: a check followed by a rename
    would let both succeed; the link that fails if the name exists lets exactly one."""
    path = tmp_path / "r.npz"
    both_staged = threading.Barrier(2, timeout=30)
    outcomes = {}

    def writer(name):
        def write(handle):
            handle.write(name.encode())
            both_staged.wait()

        try:
            io.write_atomically(path, write)  # (what rh_ddp.io.save_results writes with)
            outcomes[name] = "published"
        except ResultFileError as exc:
            outcomes[name] = str(exc)

    threads = [threading.Thread(target=writer, args=(name,)) for name in ("first", "second")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert sum(v == "published" for v in outcomes.values()) == 1, outcomes
    loser = next(v for v in outcomes.values() if v != "published")
    assert "already exists" in loser
    winner = next(k for k, v in outcomes.items() if v == "published")
    assert path.read_bytes() == winner.encode() and _names(tmp_path) == {"r.npz"}


# -- all or nothing ---------------------------------------------------------------------------------------------
def test_when_the_second_file_cannot_be_published_the_first_is_taken_back(tmp_path):
    old_figure = tmp_path / "fig.png"
    old_figure.write_bytes(b"old figure")
    with pytest.raises(OutputError, match="already exists"):
        with StagedOutputs() as outputs:
            outputs.add(tmp_path / "r.npz", _write(b"result"), what="result file")
            outputs.add(old_figure, _write(b"new figure"), force=True, what="figure")
            outputs.add(tmp_path / "v.html", _write(b"page"), what="HTML file")
            (tmp_path / "v.html").write_bytes(b"someone else's")  # appears after the check, before the publish
    assert not (tmp_path / "r.npz").exists()
    assert old_figure.read_bytes() == b"old figure"  # the replaced file is back
    assert (tmp_path / "v.html").read_bytes() == b"someone else's"
    assert _names(tmp_path) == {"fig.png", "v.html"}  # no temporary file, no backup


def test_enospc_while_writing_is_one_sentence_and_leaves_nothing(tmp_path, result, monkeypatch):
    def disk_full(handle, **arrays):
        handle.write(b"PK\x03\x04 half a zip")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez", disk_full)
    with pytest.raises(ResultFileError, match=r"could not write the result file .*r\.npz: No space left on device") \
            as e:
        save_result(tmp_path / "r.npz", result)
    _one_sentence(e)
    assert _names(tmp_path) == set()


def test_a_failed_run_takes_back_the_files_and_folders_it_staged(tmp_path):
    figures = tmp_path / "out" / "figures"

    def io_error(handle):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    with pytest.raises(OutputError, match="could not write the figure .*b.png: Input/output error"):
        with StagedOutputs() as outputs:
            outputs.add(figures / "a.png", _write(b"a"), force=True, what="figure", create_folder=True)
            assert not (figures / "a.png").exists() and len(_names(figures)) == 1  # staged, not yet published
            outputs.add(figures / "b.png", io_error, force=True, what="figure", create_folder=True)
    assert _names(tmp_path) == set()  # the folders the run created are gone too


def test_an_interrupt_while_writing_leaves_no_temporary_file(tmp_path):
    def interrupted(handle):
        handle.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with StagedOutputs() as outputs:
            outputs.add(tmp_path / "a.npz", _write(b"a"))
            outputs.add(tmp_path / "b.npz", interrupted)
    assert _names(tmp_path) == set()


def test_the_same_name_twice_in_one_run_is_refused(tmp_path):
    with pytest.raises(OutputError, match="give two different names"):
        with StagedOutputs() as outputs:
            outputs.add(tmp_path / "a", _write(b"1"), what="result file")
            outputs.add(tmp_path / "." / "a", _write(b"2"), what="HTML file")
    assert _names(tmp_path) == set()


def test_a_published_file_has_a_plain_files_mode_and_round_trips(tmp_path, result):
    path = save_result(tmp_path / "r.npz", result)
    umask = os.umask(0)
    os.umask(umask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~umask
    assert load_result(path)[0].worst_cost == result.worst_cost
    with pytest.raises(ResultFileError, match="already exists"):
        save_result(path, result)
    assert _names(tmp_path) == {"r.npz"}


def test_without_hard_links_the_name_is_still_claimed_exclusively(tmp_path, monkeypatch):
    def no_hard_links(*args, **kwargs):
        raise OSError(errno.EPERM, os.strerror(errno.EPERM))

    monkeypatch.setattr("rh_ddp.outputs.os.link", no_hard_links)
    path = tmp_path / "r.npz"
    write_atomically(path, _write(b"first"))
    with pytest.raises(OutputError, match="already exists"):
        write_atomically(path, _write(b"second"))
    assert path.read_bytes() == b"first" and _names(tmp_path) == {"r.npz"}
