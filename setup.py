"""The optional compiled contact node, ``rh_ddp._contact_node`` from ``csrc/contact_node.cpp``, and the numba kernels
compiled ahead into the package's cache (everything else about the package is in pyproject.toml; rh_ddp/compiled.py
says what the node does and when it is used, rh_ddp/kernel_cache.py and rh_ddp/precompile.py what the cache holds).

It is compiled against the Pinocchio headers and libraries that the ``pin`` wheel ships in its ``cmeel.prefix``
(pyproject.toml's build requirements bring pin and the Eigen headers into pip's isolated build environment). If it
cannot be built (no C++ compiler, no Pinocchio to build against, RH_DDP_NO_COMPILED=1 at install) the install goes
on without it and rh-ddp computes the same numbers in Python.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
DISABLE_VARIABLE = "RH_DDP_NO_COMPILED"


def _cmeel_prefix() -> Path | None:
    """The ``cmeel.prefix`` holding the Pinocchio that ``import pinocchio`` would load here: its include/ and lib/."""
    spec = importlib.util.find_spec("pinocchio")
    if spec is None or spec.origin is None:
        return None
    # .../cmeel.prefix/lib/python3.X/site-packages/pinocchio/__init__.py
    prefix = Path(spec.origin).resolve().parents[4]
    if not (prefix / "include" / "pinocchio" / "config.hpp").is_file():
        return None
    return prefix


def _eigen_include() -> Path | None:
    """Eigen's headers: the cmeel-eigen wheel's (a build requirement) wherever it is on sys.path, else Debian's.
    Not necessarily beside Pinocchio's: when the target environment already has pin (a reinstall, or CI's second
    `pip install ".[test]"`), ``import pinocchio`` finds that one, while the build requirements' Eigen lies in pip's
    isolated build environment."""
    for entry in sys.path:
        include = Path(entry) / "cmeel.prefix" / "include" / "eigen3"
        if (include / "Eigen" / "Core").is_file():
            return include
    debian = Path("/usr/include/eigen3")
    return debian if (debian / "Eigen" / "Core").is_file() else None


class OptionalBuildExt(build_ext):
    """build_ext that leaves the contact node out, with a warning, instead of failing the install."""

    def run(self):
        if os.environ.get(DISABLE_VARIABLE, "") not in ("", "0"):
            print(f"rh-ddp: {DISABLE_VARIABLE} is set, the compiled contact node is not built", file=sys.stderr)
            return
        prefix = _cmeel_prefix()
        if prefix is None:
            print("rh-ddp: no Pinocchio headers (the pin wheel's cmeel.prefix) to build against, the compiled "
                  "contact node is not built", file=sys.stderr)
            return
        eigen = _eigen_include()
        if eigen is None:
            print("rh-ddp: no Eigen headers (the cmeel-eigen wheel) to build against, the compiled contact node is "
                  "not built", file=sys.stderr)
            return
        for ext in self.extensions:
            ext.include_dirs = [str(HERE / "csrc" / "definitions_in_libpinocchio"), str(prefix / "include"),
                                str(eigen)] + ext.include_dirs
            ext.library_dirs = [str(prefix / "lib")] + ext.library_dirs
        try:
            super().run()
        except Exception as err:  # noqa: BLE001 - any failure to build leaves the Python path, which is complete
            print(f"rh-ddp: the compiled contact node was not built ({err}); the Python path is used",
                  file=sys.stderr)
            return
        for ext in self.extensions:
            _record_checksum(Path(self.get_ext_fullpath(ext.name)))


def _record_checksum(module_file: Path) -> None:
    """Beside the built module, its SHA-256 (rh_ddp/compiled.py checks it before loading the module, so that a
    damaged file is never mapped into a process)."""
    if not module_file.is_file():
        return
    with open(module_file, "rb") as f:
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    record = module_file.with_name(module_file.name.partition(".")[0] + ".sha256")
    record.write_text(f"{digest}  {module_file.name}\n")


class PrecompilingBuildPy(build_py):
    """build_py that then compiles the Quickstart's numba kernels (``python -m rh_ddp.precompile`` on the copy in
    the build tree) into that copy's ``rh_ddp/_kernel_cache``, which the wheel and so the install carry: the
    cache's key is the kernel files' contents and numba's and numpy's versions (rh_ddp/kernel_cache.py), so it is
    valid where pip installs the files, with the same versions on the same CPU; anything else compiles on first
    use as without it. Left out of editable installs (the source tree's own cache fills on first use) and, with a
    warning, where it fails (no numba in the build environment): the install goes on and the first run compiles."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        # the build tree first; pip's isolated build environment reaches the child through PYTHONPATH too
        path = [os.path.abspath(self.build_lib)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
        env.update(PYTHONPATH=os.pathsep.join(path), PYTHONDONTWRITEBYTECODE="1")
        print("rh-ddp: compiling the numba kernels into the package's cache (python -m rh_ddp.precompile)",
              file=sys.stderr)
        try:
            done = subprocess.run([sys.executable, "-m", "rh_ddp.precompile"], env=env, cwd=self.build_lib,
                                  capture_output=True, text=True)
        except OSError as err:
            done = subprocess.CompletedProcess([], 1, "", str(err))
        summary = done.stdout.strip().splitlines()[-1:] or [""]
        if done.returncode != 0:
            print(f"rh-ddp: not every numba kernel was compiled ahead; the first run compiles the rest ({summary[0]} "
                  f"{done.stderr.strip()[-1500:]})", file=sys.stderr)
        else:
            print(summary[0], file=sys.stderr)


contact_node = Extension(
    "rh_ddp._contact_node",
    sources=["csrc/contact_node.cpp"],
    language="c++",
    # Pinocchio's own interface definitions (its pinocchioTargets.cmake): the MPL/Fusion limits change the layout of
    # its variant types, PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION declares the instantiations libpinocchio_default has
    define_macros=[("NDEBUG", None), ("PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", None),
                   ("BOOST_MPL_LIMIT_LIST_SIZE", "30"), ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
                   ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None), ("BOOST_FUSION_INVOKE_MAX_ARITY", "12")],
    # no -march: Eigen's alignment (and so the layout of Pinocchio's types) must be the wheel's, built for baseline
    # x86-64; -O2, since the node's own code is glue and the algorithms are the library's; -g0 against Python's
    # own -g: with it the module is 15 MB of debug information on the headers' templates, without it some 400 KB
    extra_compile_args=["-std=c++17", "-O2", "-g0", "-Wno-deprecated-declarations"],
    # resolved at run time against the copies that `import pinocchio` has already loaded (rh_ddp/compiled.py
    # imports it first; the dynamic linker matches them by soname), so no rpath into the build environment
    libraries=["pinocchio_default", f"boost_python{sys.version_info.major}{sys.version_info.minor}"],
    optional=True,
)

setup(ext_modules=[contact_node], cmdclass={"build_ext": OptionalBuildExt, "build_py": PrecompilingBuildPy})
