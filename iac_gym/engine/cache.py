"""The on-disk cache of the package's compiled functions: one folder, checked before numba reads it.

numba's cache files are pickles, so a folder anybody else can write is a way to run their code.
Every function the package compiles goes through ``jit``, which caches it in one folder and in
no other (never ``NUMBA_CACHE_DIR``, the package's ``__pycache__`` or numba's user-wide folder):

- **Location.** ``IAC_GYM_KERNEL_DIR`` if set and not empty, else ``$XDG_CACHE_HOME/iac_gym/kernels``,
  else ``~/.cache/iac_gym/kernels``; created owner-only (0o700). Inside it, one subfolder per
  version of the engine's sources, so an edit to them never loads a stale kernel.
- **Trust.** Before numba reads anything, the folder must be owned by this user and not
  writable by group or others, its ancestors owned by root or this user (and sticky where
  world-writable), and everything in it owned by this user. Otherwise a ``KernelCacheWarning``
  names the folder and the reason, and the process compiles in memory.
- **Damage.** A cache that fails to load is deleted and recompiled, with a warning (``compile``).
- **Read-only folder.** Its (checked) files are copied into a private temporary folder and used
  from there; nothing is written where others could read it.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import os
import shutil
import stat
import tempfile
import warnings
import weakref
from pathlib import Path

import numba

KERNEL_DIR_ENV = "IAC_GYM_KERNEL_DIR"
_POSIX = hasattr(os, "geteuid")  # elsewhere (Windows) the folder under the user's profile is all we rely on
_PACKAGE = Path(__file__).resolve().parents[1]


class KernelCacheWarning(UserWarning):
    """The cache folder cannot be used (untrusted, damaged or read-only): see the message."""


class UntrustedCache(Exception):
    """A cache path fails the ownership/permission checks; the message says which and why."""


def kernel_folder() -> Path:
    """The cache folder (absolute): ``IAC_GYM_KERNEL_DIR``, else the user's cache folder."""
    explicit = os.environ.get(KERNEL_DIR_ENV, "")
    if explicit:
        return Path(explicit).expanduser().absolute()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache"  # XDG: ignore relative paths
    return base / "iac_gym" / "kernels"


def check_private_dir(path: Path) -> None:
    """Raise ``UntrustedCache`` unless ``path`` is a folder only this user can write.

    Its ancestors must be owned by root or the user (their owner could swap the folder), and
    sticky if world-writable (like /tmp); group-writable ancestors pass (with user private
    groups they are the norm), since a folder swapped in by a group member fails the owner check.
    """
    path = Path(path)
    st = os.lstat(path)
    if not _POSIX:
        return
    if not stat.S_ISDIR(st.st_mode):
        raise UntrustedCache(f"{path} is not a directory")
    _check_owner(path, st)
    if st.st_mode & 0o022:
        raise UntrustedCache(f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})")
    for parent in path.parents:
        pst = os.stat(parent)
        if pst.st_uid not in (0, os.geteuid()):
            raise UntrustedCache(f"{parent}, a parent of {path}, is owned by uid {pst.st_uid}")
        if pst.st_mode & 0o002 and not pst.st_mode & stat.S_ISVTX:
            raise UntrustedCache(f"{parent}, a parent of {path}, is world-writable without the sticky bit")


def check_own_file(path: Path, folder_private: bool, kind: int = stat.S_IFREG) -> None:
    """Raise ``UntrustedCache`` unless ``path`` is a regular file (or a folder, with ``kind``
    ``stat.S_IFDIR``) of this user that others cannot write; group/other write bits are tolerated
    when ``folder_private`` (nobody else can reach it: numba writes its files with the process
    umask, 0o664 under the common 002)."""
    st = os.lstat(path)
    if stat.S_IFMT(st.st_mode) != kind:
        raise UntrustedCache(f"{path} is not a {'folder' if kind == stat.S_IFDIR else 'regular file'}")
    _check_owner(path, st)
    if _POSIX and st.st_mode & 0o022 and not folder_private:
        raise UntrustedCache(f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})")


def _check_owner(path: Path, st: os.stat_result) -> None:
    if _POSIX and st.st_uid != os.geteuid():
        raise UntrustedCache(f"{path} is owned by uid {st.st_uid}, not by this user (uid {os.geteuid()})")


def _engine_version() -> str:
    """Hash of the sources the compiled engine is built from (numba keys a cache on its own file
    only) and of the numba settings that change the machine code."""
    config = numba.config
    digest = hashlib.sha256(f"{numba.__version__} {config.BOUNDSCHECK} {config.OPT} {config.DEBUGINFO_DEFAULT}".encode())
    engine = [path for path in (_PACKAGE / "engine").glob("*.py") if path.name != "__main__.py"]  # the warm-up
    for path in sorted([*engine, _PACKAGE / "control.py", _PACKAGE / "_linalg.py"]):
        digest.update(b"\0" + path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def _warn(folder: Path, reason: str) -> None:
    warnings.warn(f"iac_gym kernel cache {folder}: {reason}; compiling in memory", KernelCacheWarning, stacklevel=4)


@functools.cache
def active_folder() -> Path | None:
    """The checked folder numba caches into this process, or None (compiled in memory, warned once)."""
    folder = kernel_folder()
    try:
        if not folder.exists():
            folder.mkdir(mode=0o700, parents=True)
        check_private_dir(folder)
        private = stat.S_IMODE(os.stat(folder).st_mode) & 0o077 == 0
        for root, dirs, files in os.walk(folder):
            for name in dirs:
                check_own_file(Path(root, name), private, stat.S_IFDIR)
            for name in files:
                check_own_file(Path(root, name), private)
    except UntrustedCache as exc:
        _warn(folder, str(exc))
        return None
    except OSError as exc:
        _warn(folder, f"not usable ({exc})")
        return None
    if not os.access(folder, os.W_OK) or not _writable(folder):
        copy = Path(tempfile.mkdtemp(prefix="iac_gym_kernels_"))  # 0o700
        atexit.register(shutil.rmtree, copy, True)
        shutil.copytree(folder, copy, dirs_exist_ok=True, symlinks=True)
        if not any(folder.iterdir()):
            _warn(folder, "read-only and empty (compiled kernels are kept in a private temporary folder)")
        folder = copy
    return folder / f"engine-{_engine_version()}"


def _writable(folder: Path) -> bool:
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def jit(func=None, **options):
    """``numba.njit`` with the package's cache, as ``@jit`` or ``@jit(**options)``.

    The function is cached in ``active_folder()`` (or compiled in memory where that is None, or
    where it has no source file, as in an interactive session); ``cache`` is not an option.
    """
    if func is None:
        return lambda f: _cached(numba.njit(**options)(f))
    return _cached(numba.njit(**options)(func))


def is_package_function(dispatcher) -> bool:
    """Whether ``dispatcher`` was made by ``jit`` (compiled with the package's cache rule)."""
    return dispatcher in _MADE_BY_JIT


_MADE_BY_JIT: weakref.WeakSet = weakref.WeakSet()


def _cached(dispatcher):
    _MADE_BY_JIT.add(dispatcher)
    folder = active_folder()
    if folder is None:
        return dispatcher
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(folder)  # read once, by the locator numba creates here
    try:
        dispatcher.enable_caching()
    except RuntimeError:  # no source file (an interactive session): no locator
        pass
    finally:
        numba.config.CACHE_DIR = saved
    return dispatcher


def discard_damaged(exc: Exception) -> None:
    """After ``exc`` while loading from the cache: warn, and delete the cache's indexes so that
    everything is recompiled (and saved again)."""
    folder = active_folder()
    if folder is None:
        raise exc
    warnings.warn(f"iac_gym kernel cache {folder.parent} is damaged ({type(exc).__name__}: {exc}); "
                  "deleting it and recompiling", KernelCacheWarning, stacklevel=3)
    for path in folder.rglob("*.nb[ic]"):
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
