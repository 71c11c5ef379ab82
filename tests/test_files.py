"""``jaxplore.files.write_atomic``: the old or the new whole file, never a part, no temporary left."""

from __future__ import annotations

import pytest

from jaxplore.files import write_atomic


def test_writes_replaces_and_makes_the_folder(tmp_path):
    path = tmp_path / "new" / "folder" / "map.yaml"
    assert write_atomic(path, b"first") == path and path.read_bytes() == b"first"
    write_atomic(path, b"second, longer")
    assert path.read_bytes() == b"second, longer"
    assert sorted(p.name for p in path.parent.iterdir()) == ["map.yaml"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "checkpoint.msgpack"
    write_atomic(path, b"the good one")
    with pytest.raises(TypeError):
        write_atomic(path, "not bytes")  # fails inside the write, after the temporary was made
    assert path.read_bytes() == b"the good one"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.msgpack"]
