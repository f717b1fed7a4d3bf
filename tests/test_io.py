"""`jaxtalk._io.Outputs`: a command's outputs are written all or none."""

import os

import pytest

from jaxtalk import _io


def test_outputs_appear_together_on_success(tmp_path):
    with _io.Outputs() as out:
        a, b, c = out.file(tmp_path / "a.txt"), out.file(tmp_path / "b.json"), out.folder(tmp_path / "frames")
        assert a.parent == tmp_path and a.name.startswith(".a.txt.") and a.suffix == ".txt"
        a.write_text("a")
        b.write_text("{}")
        (c / "f0.png").write_bytes(b"png")
        assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.json", "frames"]
    assert (tmp_path / "frames" / "f0.png").read_bytes() == b"png"
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


@pytest.mark.parametrize("failure", [ValueError("bad"), KeyboardInterrupt()])
def test_an_error_leaves_nothing_and_keeps_what_was_there(tmp_path, failure):
    (tmp_path / "b.json").write_text("mine")
    with pytest.raises(type(failure)), _io.Outputs(overwrite=True) as out:
        out.file(tmp_path / "a.txt").write_text("new")
        out.file(tmp_path / "b.json").write_text("new")
        (out.folder(tmp_path / "frames") / "f0.png").write_bytes(b"png")
        raise failure
    assert [p.name for p in tmp_path.iterdir()] == ["b.json"]
    assert (tmp_path / "b.json").read_text() == "mine"


def test_every_output_is_checked_when_it_is_claimed(tmp_path):
    (tmp_path / "old.txt").write_text("mine")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    (tmp_path / "empty").mkdir()
    cases = [
        (lambda o: o.file(tmp_path / "nodir" / "a.txt", "--timeline"),
         f"--timeline {tmp_path / 'nodir' / 'a.txt'}: the folder {tmp_path / 'nodir'} does not exist"),
        (lambda o: o.file(tmp_path / "old.txt", "--wav"), "exists already (use --force to overwrite)"),
        (lambda o: o.file(tmp_path / "empty"), "is a folder, not a file"),
        (lambda o: o.folder(tmp_path / "old.txt"), "is a file, not a folder"),
        (lambda o: o.folder(tmp_path / "full"), "exists and is not empty (use --force to overwrite)"),
    ]  # fmt: skip
    for claim, message in cases:
        with pytest.raises(ValueError) as err, _io.Outputs() as out:
            out.file(tmp_path / "first.txt")  # claimed first: removed with the failed claim
            claim(out)
        assert message in str(err.value)
    with pytest.raises(ValueError, match="named twice"), _io.Outputs() as out:
        out.file(tmp_path / "same.txt")
        out.file(tmp_path / "same.txt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "full", "old.txt"]
    with _io.Outputs() as out:  # an empty folder may be filled without --force
        (out.folder(tmp_path / "empty") / "y").write_text("y")
    assert [p.name for p in (tmp_path / "empty").iterdir()] == ["y"]


def test_overwrite_replaces_a_folder_whole(tmp_path):
    (tmp_path / "head").mkdir()
    (tmp_path / "head" / "stale.png").write_bytes(b"old")
    with _io.Outputs(overwrite=True) as out:
        (out.folder(tmp_path / "head") / "new.png").write_bytes(b"new")
    assert [p.name for p in (tmp_path / "head").iterdir()] == ["new.png"]
    assert [p.name for p in tmp_path.iterdir()] == ["head"]


def test_missing_parents_are_made_only_on_success(tmp_path):
    with pytest.raises(RuntimeError), _io.Outputs() as out:
        out.folder(tmp_path / "tracks" / "s1", parents=True)
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []
    with _io.Outputs() as out:
        (out.folder(tmp_path / "tracks" / "s1", parents=True) / "index.json").write_text("{}")
    assert (tmp_path / "tracks" / "s1" / "index.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["tracks"]
