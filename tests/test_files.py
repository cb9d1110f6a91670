"""Atomic writes (esail_jax._io.files): the file appears whole or not at all, with the permissions a plain write gives."""

import os
import stat

import pytest

from esail_jax._io.files import write_atomically, write_text_atomically


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.skipif(os.name != "posix", reason="POSIX permission bits")
@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_a_new_file_gets_the_permissions_of_a_plain_write(tmp_path, umask):
    """Not the temporary file's private 0o600: a result others in the group (or everyone) may read as the
    user's umask says, like ``open(path, "w")``'s."""
    old = os.umask(umask)
    try:
        write_text_atomically(tmp_path / "result.txt", "x")
        with open(tmp_path / "plain.txt", "w") as f:
            f.write("x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "result.txt") == _mode(tmp_path / "plain.txt") == 0o666 & ~umask


@pytest.mark.skipif(os.name != "posix", reason="POSIX permission bits")
def test_a_replaced_file_keeps_its_permissions(tmp_path):
    path = tmp_path / "result.txt"
    path.write_text("old")
    os.chmod(path, 0o604)
    write_text_atomically(path, "new")
    assert path.read_text() == "new" and _mode(path) == 0o604


def test_a_failed_write_leaves_the_file_as_it_was_and_no_temporary(tmp_path):
    path = tmp_path / "result.txt"
    path.write_text("old")

    def fail(tmp):
        with open(tmp, "w") as f:
            f.write("half")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        write_atomically(path, fail)
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.txt"]
