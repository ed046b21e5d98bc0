"""roboeye.fileio: what exists at an output path is refused or written through, never
replaced; modes; several outputs all or nothing. FIFOs, sockets and symlinks are made in a
temporary directory: never a real device (as root the old writer replaced it)."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.cli import main
from roboeye.fileio import OutputError, OutputSet, atomic_write_bytes


def test_a_fifo_at_the_output_is_refused_and_stays_a_fifo(tmp_path: Path) -> None:
    fifo = tmp_path / "out.yaml"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        atomic_write_bytes(fifo, b"data")
    assert stat.S_ISFIFO(fifo.lstat().st_mode)
    assert [p.name for p in tmp_path.iterdir()] == ["out.yaml"]  # no temp file left


def test_a_socket_at_the_output_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "report.png"
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(path))
    try:
        with pytest.raises(OutputError, match=r"report\.png: exists and is not a regular"):
            atomic_write_bytes(path, b"png")
        assert stat.S_ISSOCK(path.lstat().st_mode)
    finally:
        server.close()


def test_a_directory_at_the_output_is_refused(tmp_path: Path) -> None:
    (tmp_path / "camera.yaml").mkdir()
    with pytest.raises(OutputError, match="is a directory"):
        atomic_write_bytes(tmp_path / "camera.yaml", b"x")


def test_a_symlink_is_written_through_and_stays_a_link(tmp_path: Path) -> None:
    target = tmp_path / "real" / "camera.yaml"
    target.parent.mkdir()
    target.write_bytes(b"old")
    target.chmod(0o604)
    link = tmp_path / "camera.yaml"
    link.symlink_to(target)
    atomic_write_bytes(link, b"new")
    assert link.is_symlink() and target.read_bytes() == b"new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o604


def test_a_symlink_to_a_fifo_is_refused(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "out").symlink_to(tmp_path / "pipe")
    with pytest.raises(OutputError, match="not a regular file"):
        atomic_write_bytes(tmp_path / "out", b"x")
    assert stat.S_ISFIFO((tmp_path / "pipe").lstat().st_mode)


@settings(max_examples=20, deadline=None)
@given(mode=st.integers(0o400, 0o777), umask=st.sampled_from([0o022, 0o077, 0o002, 0o027]))
def test_modes_existing_kept_new_from_the_umask(tmp_path_factory, mode: int, umask: int) -> None:
    folder = tmp_path_factory.mktemp("modes")
    existing = folder / "existing"
    existing.write_bytes(b"old")
    existing.chmod(mode)
    old_umask = os.umask(umask)
    try:
        atomic_write_bytes(existing, b"new")
        atomic_write_bytes(folder / "fresh", b"new")
    finally:
        os.umask(old_umask)
    assert stat.S_IMODE(existing.stat().st_mode) == mode
    assert stat.S_IMODE((folder / "fresh").stat().st_mode) == 0o666 & ~umask


def test_an_output_set_writes_nothing_when_a_later_output_fails(tmp_path: Path) -> None:
    (tmp_path / "camera.yaml").write_bytes(b"previous calibration")
    (tmp_path / "report.png").mkdir()
    with pytest.raises(OutputError), OutputSet() as outputs:
        outputs.add(tmp_path / "camera.yaml", b"new calibration")
        outputs.add(tmp_path / "report.png", b"png")
    assert (tmp_path / "camera.yaml").read_bytes() == b"previous calibration"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["camera.yaml", "report.png"]


def test_an_interrupt_discards_staged_files_and_new_folders(tmp_path: Path) -> None:
    out = tmp_path / "new" / "deeper"
    with pytest.raises(KeyboardInterrupt), OutputSet() as outputs:
        outputs.add(out / "a.jpg", b"a")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_a_dropped_output_set_cleans_up(tmp_path: Path) -> None:
    outputs = OutputSet()
    outputs.add(tmp_path / "a.jpg", b"a")
    assert len(list(tmp_path.iterdir())) == 1  # the staged temp file
    del outputs
    assert list(tmp_path.iterdir()) == []


def test_stale_files_are_removed_only_at_commit(tmp_path: Path) -> None:
    (tmp_path / "scene_0005.jpg").write_bytes(b"old")
    with OutputSet() as outputs:
        outputs.remove([tmp_path / "scene_0005.jpg", tmp_path / "scene_0000.jpg"])
        outputs.add(tmp_path / "scene_0000.jpg", b"new")
        assert (tmp_path / "scene_0005.jpg").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene_0000.jpg"]


def test_an_output_under_a_file_names_the_path(tmp_path: Path) -> None:
    (tmp_path / "file").write_bytes(b"x")
    with pytest.raises(OutputError, match=r"file/sub/out.yaml: Not a directory"):
        atomic_write_bytes(tmp_path / "file" / "sub" / "out.yaml", b"x")


@pytest.mark.parametrize("kind", ["fifo", "socket", "dir"])
def test_markers_print_refuses_a_special_output(tmp_path: Path, capsys, kind: str) -> None:
    out = tmp_path / "m.pdf"
    server = None
    if kind == "fifo":
        os.mkfifo(out)
    elif kind == "socket":
        server = socket.socket(socket.AF_UNIX)
        server.bind(str(out))
    else:
        out.mkdir()
    try:
        status = main(["markers", "print", "--dictionary", "DICT_4X4_50", "--ids", "1",
                       "--length-mm", "30", "--dpi", "50", "--output", str(out)])
    finally:
        if server is not None:
            server.close()
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and str(out) in err
    assert [p.name for p in tmp_path.iterdir()] == ["m.pdf"]


@pytest.mark.parametrize("second", ["same", "symlink", "hardlink"])
def test_an_output_set_refuses_a_second_file_for_one_target(tmp_path: Path, second: str) -> None:
    target = tmp_path / "camera.yaml"
    target.write_bytes(b"old")
    other = {"same": target, "symlink": tmp_path / "link", "hardlink": tmp_path / "hard"}[second]
    if second == "symlink":
        other.symlink_to(target)
    elif second == "hardlink":
        os.link(target, other)
    with pytest.raises(OutputError, match="two outputs of this command"), OutputSet() as outputs:
        outputs.add(target, b"camera")
        outputs.add(other, b"report")
    assert target.read_bytes() == b"old"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
