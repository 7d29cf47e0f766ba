"""Where the compiled kernels are cached on disk, and when a cached kernel may be loaded: numba's own cache with
a key and a location of the package's own (issue 33, "The first run").

numba's ``cache=True`` keeps a kernel beside its source file (``__pycache__``) or in the user's cache directory,
valid for that file alone. This module gives the package's kernels (the files in :data:`KERNEL_MODULES`) one key,
:func:`kernel_stamp`: the SHA-256 of those files' contents together with the versions of numba, llvmlite and
numpy. A file's path and modification time are not part of it, so a cache filled in the build tree
(:mod:`rh_ddp.precompile`, run by setup.py's build) is valid in the installed copy that pip writes elsewhere with
new modification times. numba's index adds, per entry, the kernel's signature, its bytecode's hash, the Python
version and the CPU (its name and features, ``codegen.magic_tuple()``). An entry is loaded only when all of these
match; anything else (other contents, another numba or numpy, another CPU, an unreadable file) is a miss, and the
kernel compiles as it would without a cache. The same machine code runs either way, so the results are the
same bit for bit.

Locations (:func:`cache_locations`), chosen once a process:

* ``NUMBA_CACHE_DIR`` set: there alone (numba's meaning of it: the cache goes there instead of beside the
  source), in a subfolder named after the package's folder.
* otherwise the package's own folder :data:`CACHE_FOLDER` (``rh_ddp/_kernel_cache``), which the install fills
  and where later compilations (another robot's sizes) are added while it is writable;
* where it is not writable (a system-wide install), new entries go to numba's user-wide cache directory
  (``~/.cache/numba``), and the installed folder is still read first.

With no writable location at all the installed entries still load, and a kernel they lack compiles in memory.
Functions outside those files (a test's own kernel) keep numba's ``cache=True`` (:func:`rh_ddp.jit.njit_cached`).
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
from importlib import metadata

import numba
from numba.core import config
from numba.core.caching import CompileResultCacheImpl, FunctionCache, IndexDataCacheFile, _CacheLocator
from numba.misc.appdirs import AppDirs

__all__ = ["CACHE_FOLDER", "KERNEL_MODULES", "KernelCache", "cache_locations", "is_kernel_file", "kernel_stamp"]

PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
#: The folder inside the package that holds the cache.
CACHE_FOLDER = "_kernel_cache"
#: The package's kernel modules (files of :data:`PACKAGE_DIR`), the only ones whose functions use this cache. The
#: key hashes them all: a kernel that calls another module's kernel is recompiled when that module changes too.
KERNEL_MODULES = ("jit.py", "kernel_cache.py", "kernels.py", "rollout_kernel.py", "worst_case_kernels.py")


def _version(distribution: str, module) -> str:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return getattr(module, "__version__", "unknown")


def kernel_stamp(package_dir: str = PACKAGE_DIR) -> str:
    """The key of every cached kernel of the package in ``package_dir``: a SHA-256 over numba's, llvmlite's and
    numpy's versions and the names and contents of the :data:`KERNEL_MODULES` files (not their paths or
    modification times)."""
    return _stamp(os.path.abspath(package_dir), numba.__version__)


@functools.cache
def _stamp(package_dir: str, numba_version: str) -> str:
    import llvmlite
    import numpy

    digest = hashlib.sha256()
    for part in ("numba", numba_version, "llvmlite", _version("llvmlite", llvmlite), "numpy", numpy.__version__):
        digest.update(part.encode() + b"\0")
    for name in KERNEL_MODULES:
        with open(os.path.join(package_dir, name), "rb") as f:
            contents = f.read()
        digest.update(name.encode() + b"\0" + hashlib.sha256(contents).digest())
    return digest.hexdigest()


def is_kernel_file(py_file: str) -> bool:
    """Whether ``py_file`` is one of the package's kernel modules (the ones this cache serves)."""
    path = os.path.abspath(py_file)
    return os.path.dirname(path) == PACKAGE_DIR and os.path.basename(path) in KERNEL_MODULES


def _writable(folder: str) -> bool:
    try:
        os.makedirs(folder, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _user_folder(parent: str) -> str:
    """A folder of the package's own under ``parent``, named as numba names its per-source-folder caches."""
    return os.path.join(parent, "rh_ddp_" + hashlib.sha1(PACKAGE_DIR.encode()).hexdigest())


@functools.cache
def cache_locations() -> tuple[str | None, tuple[str, ...]]:
    """(the folder new entries are written to, or None where none is writable; the folders read after it, in
    order): see the module's docstring."""
    if config.CACHE_DIR:
        folder = _user_folder(config.CACHE_DIR)
        return (folder if _writable(folder) else None), ()
    installed = os.path.join(PACKAGE_DIR, CACHE_FOLDER)
    if _writable(installed):
        return installed, ()
    user = _user_folder(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    return (user if _writable(user) else None), (installed,)


class _PackageLocator(_CacheLocator):
    """numba's cache locator for the package's kernels: the folder of :func:`cache_locations`, keyed by
    :func:`kernel_stamp` instead of the source file's own stamp."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        write, read = cache_locations()
        self.writable = write is not None
        self._cache_path = write if write is not None else read[0]
        self.read_only_paths = read if write is not None else read[1:]

    def ensure_cache_path(self):
        if self.writable:
            super().ensure_cache_path()

    def get_cache_path(self):
        return self._cache_path

    def get_source_stamp(self):
        return kernel_stamp()

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        """The locator, or None (numba then compiles in memory) for a file that is not a kernel module or when
        no folder can be written or read."""
        write, read = cache_locations()
        if not is_kernel_file(py_file) or (write is None and not read):
            return None
        return cls(py_func, py_file)


class _PackageCacheImpl(CompileResultCacheImpl):
    _locator_classes = [_PackageLocator]


class KernelCache(FunctionCache):
    """A kernel's cache: loads from the writable folder, then from the read-only ones; saves to the writable one
    (if any). Any failure to read an entry is a miss and any failure to write one is skipped: the kernel is then
    compiled, or kept in memory only, as without a cache."""

    _impl_class = _PackageCacheImpl

    def __init__(self, py_func):
        super().__init__(py_func)
        locator = self._impl.locator
        self._writable = getattr(locator, "writable", True)
        self._read_only = tuple(IndexDataCacheFile(cache_path=path, filename_base=self._impl.filename_base,
                                                   source_stamp=locator.get_source_stamp())
                                for path in getattr(locator, "read_only_paths", ()))

    def _load_overload(self, sig, target_context):
        if not self._enabled:
            return None
        try:
            key = self._index_key(sig, target_context.codegen())
            for cache_file in (self._cache_file, *self._read_only):
                data = cache_file.load(key)
                if data is not None:
                    return self._impl.rebuild(target_context, data)
        except Exception:  # noqa: BLE001 - an entry that cannot be read or rebuilt is a miss: the kernel compiles
            return None
        return None

    def save_overload(self, sig, data):
        if not self._writable:
            return
        try:
            super().save_overload(sig, data)
        except OSError:  # a full disk or a folder made read-only since: the compiled kernel stays in memory
            pass
