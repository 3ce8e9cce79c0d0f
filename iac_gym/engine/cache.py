"""The on-disk cache of the package's compiled functions: one folder, checked before numba reads it.

numba's cache files are pickles, so a folder anybody else can write is a way to run their code.
Every function the package compiles goes through ``jit``, which caches it in one folder and in
no other (never ``NUMBA_CACHE_DIR``, the package's ``__pycache__`` or numba's user-wide folder):

- **Location.** ``IAC_GYM_KERNEL_DIR`` if set and not empty, else ``$XDG_CACHE_HOME/iac_gym/kernels``,
  else ``~/.cache/iac_gym/kernels``; created owner-only (0o700). Inside it, one subfolder per
  version of the engine's sources, so an edit to them never loads a stale kernel.
- **Trust.** Before numba reads anything, the folder (its real path: symbolic links are
  resolved) must be owned by this user and not writable by group or others, every ancestor of
  that real path owned by root or this user (and sticky where world-writable), and everything in
  it owned by this user. Otherwise a ``KernelCacheWarning`` names the folder and the reason, and
  the process compiles in memory.
- **No swap after the check.** numba reads each function's files lazily, at its first call, long
  after the check. The checked folder is therefore opened once and numba works through that open
  descriptor (``/proc/self/fd/N``), so renaming or replacing the folder or any ancestor later
  changes nothing this process reads. Where ``/proc`` is missing the folder is checked again
  before every load.
- **No process-global switch.** The package's functions get a cache of their own class whose
  locator points at the folder; numba's ``CACHE_DIR`` and ``NUMBA_CACHE_LOCATOR_CLASSES`` are
  neither read nor changed.
- **Damage.** A cache that fails to load is deleted and recompiled, with a warning (``compile``).
- **Read-only folder.** Its (checked) files are copied into a private temporary folder and used
  from there; nothing is written where others could read it.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import inspect
import os
import shutil
import stat
import sys
import tempfile
import warnings
import weakref
from pathlib import Path

import numba
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    _Cache,
    _CacheLocator,
    _SourceFileBackedLocatorMixin,
)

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


def check_private_dir(path: Path) -> Path:
    """Raise ``UntrustedCache`` unless ``path`` is a folder only this user can write; return its
    real path (symbolic links resolved), the one every check is made on.

    The real path's ancestors must be owned by root or the user (their owner could swap the
    folder), and sticky if world-writable (like /tmp); group-writable ancestors pass (with user
    private groups they are the norm): the folder is opened once after the check and used
    through that descriptor, so nothing swapped in later is read.
    """
    path = Path(path)
    real = Path(os.path.realpath(path))
    seen = "" if real == path.absolute() else f" (reached through a symbolic link from {path})"
    st = os.lstat(real)
    if not _POSIX:
        return real
    if not stat.S_ISDIR(st.st_mode):
        raise UntrustedCache(f"{real}{seen} is not a directory")
    _check_owner(real, st)
    if st.st_mode & 0o022:
        raise UntrustedCache(f"{real}{seen} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})")
    for parent in real.parents:
        pst = os.lstat(parent)
        if pst.st_uid not in (0, os.geteuid()):
            raise UntrustedCache(f"{parent}, a parent of {real}{seen}, is owned by uid {pst.st_uid}")
        if pst.st_mode & 0o002 and not pst.st_mode & stat.S_ISVTX:
            raise UntrustedCache(f"{parent}, a parent of {real}{seen}, is world-writable without the sticky bit")
    return real


def check_own_file(path: Path, folder_private: bool, kind: int = stat.S_IFREG, shown: Path | None = None) -> None:
    """Raise ``UntrustedCache`` unless ``path`` is a regular file (or a folder, with ``kind``
    ``stat.S_IFDIR``) of this user that others cannot write; group/other write bits are tolerated
    when ``folder_private`` (nobody else can reach it: numba writes its files with the process
    umask, 0o664 under the common 002). ``shown``: the name messages give it (default ``path``)."""
    st = os.lstat(path)
    shown = path if shown is None else shown
    if stat.S_IFMT(st.st_mode) != kind:
        raise UntrustedCache(f"{shown} is not a {'folder' if kind == stat.S_IFDIR else 'regular file'}")
    _check_owner(shown, st)
    if _POSIX and st.st_mode & 0o022 and not folder_private:
        raise UntrustedCache(f"{shown} is writable by group or others (mode {stat.S_IMODE(st.st_mode):o})")


def _check_owner(path: Path, st: os.stat_result) -> None:
    if _POSIX and st.st_uid != os.geteuid():
        raise UntrustedCache(f"{path} is owned by uid {st.st_uid}, not by this user (uid {os.geteuid()})")


@functools.cache
def _engine_version() -> str:
    """Hash of the sources the compiled engine is built from (numba keys a cache on its own file
    only) and of the numba settings that change the machine code."""
    config = numba.config
    settings = f"{numba.__version__} {config.BOUNDSCHECK} {config.OPT} {config.DEBUGINFO_DEFAULT}"
    digest = hashlib.sha256(settings.encode())
    engine = [path for path in (_PACKAGE / "engine").glob("*.py") if path.name != "__main__.py"]  # the warm-up
    for path in sorted([*engine, _PACKAGE / "control.py", _PACKAGE / "_linalg.py"]):
        digest.update(b"\0" + path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def _warn(folder: Path, reason: str) -> None:
    warnings.warn(f"iac_gym kernel cache {folder}: {reason}; compiling in memory", KernelCacheWarning, stacklevel=4)


class _Pinned:
    """The checked folder held open: ``real`` its real path (for messages), ``path`` the path numba
    reads and writes it by (``/proc/self/fd/N`` where the platform has it, else ``real``), and
    ``recheck`` whether every load must check it again (no descriptor to hold it by)."""

    def __init__(self, real: Path, path: str, recheck: bool):
        self.real, self.path, self.recheck = real, path, recheck


def _pin(folder: Path) -> _Pinned:
    """Check ``folder`` and everything in it, open it and return how numba is to reach it.

    Raises:
        UntrustedCache: the folder, an ancestor or a file in it fails the checks.
        OSError: it cannot be opened or read.
    """
    real = check_private_dir(folder)
    fd = os.open(real, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0))
    try:
        opened, checked = os.fstat(fd), os.lstat(real)
        if (opened.st_dev, opened.st_ino) != (checked.st_dev, checked.st_ino):
            raise UntrustedCache(f"{real} changed while it was checked")
        held = _descriptor_path(fd)
        pinned = _Pinned(real, str(real), True) if held is None else _Pinned(real, held, False)
        _check_contents(Path(pinned.path), real)
    except BaseException:
        os.close(fd)
        raise
    if pinned.recheck:
        os.close(fd)
    else:
        _PINNED_FDS.append(fd)  # held for the life of the process
    return pinned


_PINNED_FDS: list[int] = []


def _descriptor_path(fd: int) -> str | None:
    """A path that reaches the open folder ``fd`` whatever happens to its name (Linux's
    ``/proc/self/fd/N``), or None where the platform has none."""
    path = f"/proc/self/fd/{fd}"
    return path if os.path.isdir(path) else None


def _check_contents(folder: Path, real: Path) -> None:
    """Raise ``UntrustedCache`` unless everything under ``folder`` (reached by that path, named
    by ``real`` in messages) belongs to this user (see ``check_own_file``)."""
    private = stat.S_IMODE(os.stat(folder).st_mode) & 0o077 == 0
    for root, dirs, files in os.walk(folder):
        shown = real / Path(root).relative_to(folder)
        for name in dirs:
            check_own_file(Path(root, name), private, stat.S_IFDIR, shown / name)
        for name in files:
            check_own_file(Path(root, name), private, shown=shown / name)


@functools.cache
def _pinned() -> _Pinned | None:
    """The checked folder numba caches into in this process, or None (compiled in memory, warned once)."""
    folder = kernel_folder()
    try:
        if not folder.exists():
            folder.mkdir(mode=0o700, parents=True)
        pinned = _pin(folder)
    except UntrustedCache as exc:
        _warn(folder, str(exc))
        return None
    except OSError as exc:
        _warn(folder, f"not usable ({exc})")
        return None
    if not os.access(pinned.path, os.W_OK) or not _writable(Path(pinned.path)):
        copy = Path(tempfile.mkdtemp(prefix="iac_gym_kernels_"))  # 0o700
        atexit.register(shutil.rmtree, copy, True)
        shutil.copytree(pinned.path, copy, dirs_exist_ok=True, symlinks=True)
        if not any(copy.iterdir()):
            _warn(folder, "read-only and empty (compiled kernels are kept in a private temporary folder)")
        try:
            pinned = _pin(copy)
        except (UntrustedCache, OSError) as exc:
            _warn(folder, f"read-only, and its private copy is not usable ({exc})")
            return None
    return pinned


def _engine_folder(root: str | Path) -> Path:
    return Path(root) / f"engine-{_engine_version()}"


def active_folder() -> Path | None:
    """The checked folder numba caches into in this process (its real path, for display), or
    None (compiled in memory, warned once)."""
    pinned = _pinned()
    return None if pinned is None else _engine_folder(pinned.real)


def _writable(folder: Path) -> bool:
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


class _PackageLocator(_SourceFileBackedLocatorMixin, _CacheLocator):
    """numba's locator for a function of the package: its files under the checked folder."""

    def __init__(self, py_func, py_file: str, folder: str):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = os.path.join(folder, self.get_suitable_cache_subpath(py_file))

    def get_cache_path(self) -> str:
        return self._cache_path


class _PackageCacheImpl(CompileResultCacheImpl):
    """numba's compile-result cache with the package's locator only (numba's own choice of
    locators, from ``CACHE_DIR`` or ``NUMBA_CACHE_LOCATOR_CLASSES``, is never consulted)."""

    def __init__(self, py_func):
        self._lineno = py_func.__code__.co_firstlineno
        source = inspect.getfile(py_func)
        self._locator = _PackageLocator(py_func, source, str(_engine_folder(_pinned().path)))
        self._locator.ensure_cache_path()
        name = f"{os.path.splitext(os.path.basename(source))[0]}.{getattr(py_func, '__qualname__', py_func.__name__)}"
        self._filename_base = self.get_filename_base(name, getattr(sys, "abiflags", ""))


class _PackageCache(FunctionCache):
    """A package function's numba cache; where the folder could not be held open, it is checked
    again before every read and write (numba reads the index before it writes one)."""

    _impl_class = _PackageCacheImpl

    def load_overload(self, sig, target_context):
        return super().load_overload(sig, target_context) if self._still_trusted() else None

    def save_overload(self, sig, data):
        if self._still_trusted():
            super().save_overload(sig, data)

    def _still_trusted(self) -> bool:
        pinned = _pinned()
        if not pinned.recheck:
            return True
        if self._enabled:
            try:
                if check_private_dir(pinned.real) != pinned.real:
                    raise UntrustedCache(f"{pinned.real} is no longer the folder that was checked")
                _check_contents(pinned.real, pinned.real)
            except (UntrustedCache, OSError) as exc:
                _warn(pinned.real, f"changed after it was checked ({exc}); not reading or writing it")
                self.disable()
        return self._enabled


def jit(func=None, **options):
    """``numba.njit`` with the package's cache, as ``@jit`` or ``@jit(**options)``.

    The function is cached in ``active_folder()`` (or compiled in memory where that is None, or
    where it has no source file, as in an interactive session); ``cache`` is not an option.
    Decorating does no filesystem work: the folder is checked at the first compilation.
    """
    if func is None:
        return lambda f: _cached(numba.njit(**options)(f))
    return _cached(numba.njit(**options)(func))


def is_package_function(dispatcher) -> bool:
    """Whether ``dispatcher`` was made by ``jit`` (compiled with the package's cache rule)."""
    return dispatcher in _MADE_BY_JIT


_MADE_BY_JIT: weakref.WeakSet = weakref.WeakSet()


class _LazyCache(_Cache):
    """A package function's cache until numba first needs it (its first compilation): only then
    is the folder checked (once per process) and the function's cache made, so importing the
    package touches no file. Without a usable folder, or for a function with no source file (an
    interactive session), it caches nothing: the function is compiled in memory."""

    def __init__(self, py_func):
        self._py_func, self._cache, self._made = py_func, None, False

    def _made_cache(self) -> _PackageCache | None:
        if not self._made:
            self._made = True
            if _pinned() is not None and os.path.exists(inspect.getfile(self._py_func)):
                try:
                    self._cache = _PackageCache(self._py_func)
                except OSError:  # the folder cannot take the function's files
                    self._cache = None
        return self._cache

    @property
    def cache_path(self):
        cache = self._made_cache()
        return None if cache is None else cache.cache_path

    def load_overload(self, sig, target_context):
        cache = self._made_cache()
        return None if cache is None else cache.load_overload(sig, target_context)

    def save_overload(self, sig, data):
        cache = self._made_cache()
        if cache is not None:
            cache.save_overload(sig, data)

    def enable(self):
        if self._made_cache() is not None:
            self._cache.enable()

    def disable(self):
        if self._made_cache() is not None:
            self._cache.disable()

    def flush(self):
        if self._made_cache() is not None:
            self._cache.flush()


def _cached(dispatcher):
    _MADE_BY_JIT.add(dispatcher)
    dispatcher._cache = _LazyCache(dispatcher.py_func)  # the attribute numba's enable_caching sets
    return dispatcher


def discard_damaged(exc: Exception) -> None:
    """After ``exc`` while loading from the cache: warn, and delete the cache's indexes so that
    everything is recompiled (and saved again)."""
    pinned = _pinned()
    if pinned is None:
        raise exc
    warnings.warn(f"iac_gym kernel cache {pinned.real} is damaged ({type(exc).__name__}: {exc}); "
                  "deleting it and recompiling", KernelCacheWarning, stacklevel=3)
    for path in _engine_folder(pinned.path).rglob("*.nb[ic]"):
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
