"""The one atomic writer: readers see the old content or the new, never a partial file."""

import pytest

from sumo_grid.atomic import atomic_dir, atomic_file, write_json_atomic, write_text_atomic


def test_failed_write_leaves_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "m.json"
    write_json_atomic(target, {"a": 1})
    with pytest.raises(RuntimeError), atomic_file(target, "w") as fh:
        fh.write('{"a": ')
        raise RuntimeError("killed mid-write")
    assert target.read_text().replace(" ", "").replace("\n", "") == '{"a":1}'
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]


def test_atomic_dir_replaces_whole_folder(tmp_path):
    final = tmp_path / "policy"
    with atomic_dir(final) as tmp:
        (tmp / "old.txt").write_text("old")
    with atomic_dir(final) as tmp:
        write_text_atomic(tmp / "new.txt", "new")
    assert sorted(p.name for p in final.iterdir()) == ["new.txt"]
    with pytest.raises(ValueError), atomic_dir(final) as tmp:
        (tmp / "half.txt").write_text("x")
        raise ValueError
    assert sorted(p.name for p in final.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy"]


def test_written_files_follow_the_umask(tmp_path):
    import os

    mask = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "r.txt", "x")
        with atomic_dir(tmp_path / "d") as tmp:
            (tmp / "f").write_text("y")
    finally:
        os.umask(mask)
    assert (tmp_path / "r.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "d").stat().st_mode & 0o777 == 0o755
