"""flowgraph.atomic: a temporary file beside the target, renamed over it; nothing left on failure."""
from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from flowgraph.atomic import atomic_path, write_atomic


@pytest.fixture
def umask022():
    """The usual umask, so that a new file's mode is known (0o644)."""
    old = os.umask(0o022)
    yield
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_the_target_gets_the_data_and_no_temporary_remains(tmp_path):
    target = tmp_path / "table.csv"
    with atomic_path(target) as tmp:
        assert os.path.dirname(tmp) == str(tmp_path)
        name = os.path.basename(tmp)
        assert name.startswith(".table.csv.") and name.endswith(".tmp.csv")
        assert os.path.exists(tmp) and not target.exists()
        with open(tmp, "w") as fh:
            fh.write("a,b\n1,2\n")
    assert target.read_text() == "a,b\n1,2\n"
    assert os.listdir(tmp_path) == ["table.csv"]


def test_a_name_without_extension_gets_none(tmp_path):
    with atomic_path(tmp_path / "README") as tmp:
        assert os.path.basename(tmp).startswith(".README.") and tmp.endswith(".tmp")
        open(tmp, "w").close()
    assert os.listdir(tmp_path) == ["README"]


def test_the_extension_is_kept_so_savez_adds_none(tmp_path):
    target = tmp_path / "x.npz"
    with atomic_path(target) as tmp:
        np.savez(tmp, a=np.arange(3))         # savez appends ".npz" to a name without it
    assert os.listdir(tmp_path) == ["x.npz"]
    with np.load(target) as f:
        assert f["a"].tolist() == [0, 1, 2]


def test_a_relative_path_and_a_str(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_atomic("r.txt", "here")
    assert (tmp_path / "r.txt").read_text() == "here"


@pytest.mark.parametrize("exc", [RuntimeError("writer crashed"), KeyboardInterrupt()])
def test_a_failure_leaves_the_previous_file_and_no_temporary(tmp_path, exc):
    target = tmp_path / "s.png"
    target.write_bytes(b"old image")
    with pytest.raises(type(exc)):
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(b"half an ima")
            raise exc
    assert target.read_bytes() == b"old image"
    assert os.listdir(tmp_path) == ["s.png"]


def test_a_failure_before_any_file_leaves_nothing(tmp_path):
    with pytest.raises(ValueError, match="no data"):
        with atomic_path(tmp_path / "new.json"):
            raise ValueError("no data")
    assert os.listdir(tmp_path) == []


def test_a_writer_that_removes_the_temporary_itself_is_fine(tmp_path):
    target = tmp_path / "t.txt"
    target.write_text("old")
    with pytest.raises(FileNotFoundError):
        with atomic_path(target) as tmp:
            os.unlink(tmp)                     # nothing to rename: os.replace fails, cleanup ignores it
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["t.txt"]


def test_an_existing_file_keeps_its_mode(tmp_path, umask022):
    target = tmp_path / "graph.yaml"
    target.write_text("old\n")
    os.chmod(target, 0o640)
    write_atomic(target, "new\n")
    assert target.read_text() == "new\n"
    assert mode(target) == 0o640


def test_a_new_file_is_0644_not_mkstemps_0600(tmp_path, umask022):
    write_atomic(tmp_path / "new.txt", b"x")
    with atomic_path(tmp_path / "lib.npz") as tmp:
        np.savez(tmp, a=np.zeros(1))
    assert mode(tmp_path / "new.txt") == 0o644
    assert mode(tmp_path / "lib.npz") == 0o644


def test_a_new_file_follows_the_umask(tmp_path):
    old = os.umask(0o077)
    try:
        write_atomic(tmp_path / "private.txt", b"x")
    finally:
        os.umask(old)
    assert mode(tmp_path / "private.txt") in (0o600, 0o644)   # 0o600 where the umask can be read (Linux)
    if os.path.exists("/proc/self/status"):
        assert mode(tmp_path / "private.txt") == 0o600


def test_an_explicit_mode_wins(tmp_path):
    target = tmp_path / "key"
    target.write_text("old")
    os.chmod(target, 0o644)
    write_atomic(target, "secret", mode=0o600)
    assert mode(target) == 0o600 and target.read_text() == "secret"


def test_parent_folders_are_created(tmp_path):
    target = tmp_path / "a" / "b" / "c.json"
    write_atomic(target, "{}\n")
    assert target.read_text() == "{}\n"
    assert os.listdir(tmp_path / "a" / "b") == ["c.json"]


def test_fsync(tmp_path):
    write_atomic(tmp_path / "m.json", "{}", fsync=True)
    with atomic_path(tmp_path / "t.csv", fsync=True) as tmp, open(tmp, "w") as fh:
        fh.write("a\n")
    assert (tmp_path / "m.json").read_text() == "{}"
    assert (tmp_path / "t.csv").read_text() == "a\n"


def test_str_and_bytes(tmp_path):
    write_atomic(tmp_path / "s.txt", "caf\u00e9\r\nline\n")          # encoded as is: no newline translation
    assert (tmp_path / "s.txt").read_bytes() == "caf\u00e9\r\nline\n".encode("utf-8")
    write_atomic(tmp_path / "l.txt", "caf\u00e9", encoding="latin-1")
    assert (tmp_path / "l.txt").read_bytes() == b"caf\xe9"
    write_atomic(tmp_path / "b.bin", b"\x00\xff")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\xff"


def test_an_unencodable_str_raises_and_leaves_the_old_file(tmp_path):
    target = tmp_path / "s.txt"
    target.write_text("old")
    with pytest.raises(UnicodeEncodeError):
        write_atomic(target, "\u20ac", encoding="ascii")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["s.txt"]


def test_replacing_twice_and_a_reader_sees_whole_files(tmp_path):
    target = tmp_path / "v.txt"
    write_atomic(target, "one")
    with atomic_path(target) as tmp:
        with open(tmp, "w") as fh:
            fh.write("tw")
            fh.flush()
            assert target.read_text() == "one"       # the old file, whole, until the rename
            fh.write("o")
    assert target.read_text() == "two"
