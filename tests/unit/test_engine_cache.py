"""The kernel cache's folder and trust checks, in this process: where the folder is, which
folders and files are trusted (owner, mode bits, every ancestor). The cache at work (compiled
once, shared, refused, repaired) is tested in fresh processes by e2e/test_kernel_cache.py."""

import os

import pytest

from iac_gym.engine import cache as engine_cache
from iac_gym.engine.cache import UntrustedCache, check_own_file, check_private_dir

OTHER_UID = 65534  # nobody
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")


def test_kernel_folder_resolution(monkeypatch, tmp_path):
    monkeypatch.setenv("IAC_GYM_KERNEL_DIR", str(tmp_path / "k"))
    assert engine_cache.kernel_folder() == tmp_path / "k"
    monkeypatch.setenv("IAC_GYM_KERNEL_DIR", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert engine_cache.kernel_folder() == tmp_path / "xdg" / "iac_gym" / "kernels"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert engine_cache.kernel_folder() == tmp_path / "home" / ".cache" / "iac_gym" / "kernels"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert engine_cache.kernel_folder() == tmp_path / "home" / ".cache" / "iac_gym" / "kernels"


def test_private_dir_checks(tmp_path):
    folder = tmp_path / "k"
    folder.mkdir(mode=0o700)
    check_private_dir(folder)
    for mode in (0o777, 0o770, 0o702):
        folder.chmod(mode)
        with pytest.raises(UntrustedCache, match="writable by group or others"):
            check_private_dir(folder)
    folder.chmod(0o755)
    check_private_dir(folder)
    (tmp_path / "file").write_text("")
    with pytest.raises(UntrustedCache, match="not a directory"):
        check_private_dir(tmp_path / "file")
    loose = tmp_path / "loose"
    (loose / "a" / "b" / "k").mkdir(parents=True, mode=0o700)
    loose.chmod(0o777)  # three levels up: every ancestor is checked, not only the parent
    with pytest.raises(UntrustedCache, match="world-writable without the sticky bit"):
        check_private_dir(loose / "a" / "b" / "k")
    loose.chmod(0o1777)  # like /tmp
    check_private_dir(loose / "a" / "b" / "k")


def test_private_dir_checks_follow_symbolic_links_to_the_real_path(tmp_path):
    real = tmp_path / "ww" / "sub" / "k"
    real.mkdir(parents=True, mode=0o700)
    (tmp_path / "ww").chmod(0o777)
    (tmp_path / "link").symlink_to(real.parent)
    with pytest.raises(UntrustedCache, match=r"ww, a parent of .*sub/k \(reached through a symbolic link from"):
        check_private_dir(tmp_path / "link" / "k")
    (tmp_path / "ww").chmod(0o755)
    assert check_private_dir(tmp_path / "link" / "k") == real  # every check is on the real path
    (tmp_path / "to-loose").symlink_to(tmp_path / "ww")
    (tmp_path / "ww").chmod(0o777)
    real.parent.chmod(0o777)
    with pytest.raises(UntrustedCache, match="world-writable without the sticky bit"):
        check_private_dir(tmp_path / "to-loose" / "sub" / "k")


@needs_root
def test_private_dir_checks_owners(tmp_path):
    folder = tmp_path / "grand" / "parent" / "k"
    folder.mkdir(parents=True, mode=0o700)
    os.chown(folder, OTHER_UID, OTHER_UID)
    with pytest.raises(UntrustedCache, match=f"owned by uid {OTHER_UID}"):
        check_private_dir(folder)
    os.chown(folder, 0, 0)
    os.chown(folder.parent.parent, OTHER_UID, OTHER_UID)  # its owner could swap the folder's parent
    with pytest.raises(UntrustedCache, match="a parent of"):
        check_private_dir(folder)


def test_own_file_checks(tmp_path):
    path = tmp_path / "f"
    path.write_text("")
    path.chmod(0o644)
    check_own_file(path, folder_private=False)
    path.chmod(0o664)
    with pytest.raises(UntrustedCache, match="writable by group or others"):
        check_own_file(path, folder_private=False)
    check_own_file(path, folder_private=True)  # nobody else can reach it
    with pytest.raises(UntrustedCache, match="not a regular file"):
        check_own_file(tmp_path, folder_private=True)
    if os.geteuid() == 0:
        os.chown(path, OTHER_UID, OTHER_UID)
        with pytest.raises(UntrustedCache, match=f"owned by uid {OTHER_UID}"):
            check_own_file(path, folder_private=True)
