"""Atomic outputs are as readable as the umask allows (temporary files start 0600, folders 0700), and a
failed write leaves neither the final name nor a temporary file."""

from __future__ import annotations

import os
import stat

import pytest

from binsight.io import atomic


@pytest.fixture
def umask():
    def set_mask(mask: int) -> None:
        os.umask(mask)

    old = os.umask(0o022)
    yield set_mask
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize(("mask", "file_mode", "dir_mode"), [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700),
                                                             (0o002, 0o664, 0o775)])
def test_files_and_staged_folders_get_the_modes_the_umask_allows(tmp_path, umask, mask, file_mode, dir_mode):
    umask(mask)
    assert atomic.umask() == mask
    atomic.write_text(tmp_path / "a.json", "{}")
    assert _mode(tmp_path / "a.json") == file_mode
    with atomic.staged_dir(tmp_path / "scene") as d:
        atomic.write_bytes(d / "x.bin", b"1")
    assert _mode(tmp_path / "scene") == dir_mode and _mode(tmp_path / "scene" / "x.bin") == file_mode


def test_a_failed_write_leaves_nothing(tmp_path):
    class BoomError(Exception):
        pass

    with pytest.raises(BoomError), atomic.staged_dir(tmp_path / "scene") as d:
        atomic.write_bytes(d / "x.bin", b"1")
        raise BoomError()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(TypeError):
        atomic.write_bytes(tmp_path / "y.bin", "not bytes")  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


def test_a_folder_of_someone_elses_files_is_never_replaced_but_an_earlier_output_is(tmp_path):
    from binsight.io.errors import BinsightError

    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("keep me")
    with pytest.raises(BinsightError, match="summary.json"), atomic.staged_dir(theirs, mine="summary.json") as t:
        (t / "summary.json").write_text("{}")
    assert (theirs / "notes.txt").read_text() == "keep me" and not (theirs / "summary.json").exists()
    (tmp_path / "empty").mkdir()
    for final in (tmp_path / "empty", tmp_path / "new", theirs):
        if final == theirs:
            (theirs / "summary.json").write_text("{}")  # now an earlier output of the command
        with atomic.staged_dir(final, mine="summary.json") as t:
            (t / "summary.json").write_text('{"v": 2}')
        assert sorted(p.name for p in final.iterdir()) == ["summary.json"]


def test_remove_stale_takes_the_temporaries_of_killed_writes_and_nothing_else(tmp_path):
    for name in (".dataset_info.json.k3j2.tmp", ".model_card.json.x1.tmp", "kept.tmp", ".hidden", "data.json"):
        (tmp_path / name).write_text("x")
    atomic.remove_stale(tmp_path, "model_card.json")
    assert not (tmp_path / ".model_card.json.x1.tmp").exists() and (tmp_path / ".dataset_info.json.k3j2.tmp").exists()
    atomic.remove_stale(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hidden", "data.json", "kept.tmp"]
