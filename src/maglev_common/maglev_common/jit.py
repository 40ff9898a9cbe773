"""How the per-sample arithmetic is compiled: the ``kernel`` decorator (numba) and its on-disk cache.

The per-sample arithmetic of every stage (the plate's equations of motion, the sensor conditioning,
the differentiators and the observer, the laws, the allocation) is written once, as ``@kernel``
functions in the module of its concept (``plate``, ``sensor``, ``estimation``, ``lti``, ``laws``,
``allocation``, ...). A kernel is the implementation: the stage objects call it for a block of
samples, the in-process loop calls the same kernels in the graph's order inside one compiled loop,
and the benchmarks time them. Kernels work on float64 (and int64) numpy arrays, C-contiguous, in SI
units, and change their state arrays in place.

Why numba: it compiles these plain-Python loops (the equations stay readable next to their
docstrings) to machine code with no build step, works with the pinned numpy, and calls from one
kernel into another without crossing back into Python, so a control step at f_s = 32 kHz costs a
few microseconds instead of hundreds.

Caching. Compiled code is kept on disk (numba's ``cache=True``), so a node does not compile at
start-up: it only loads. numba checks the source file of the function it caches but not the files
of the kernels that function calls (numba issue #1833), so a loop compiled against an old plate
kernel would survive a change of ``plate.py``, and a kernel compiled against an old constant of another
module (numba freezes a global's value) would keep it. Each kernel's cache therefore lives in a directory
named by a hash of its own module's source, of the modules that module imports at its top (their
constants), and of the same for every kernel it can call: the kernels among its module's globals when
it is decorated, and theirs in turn (imports stand at the top of a module, so these are all the kernels
it calls from other modules). A change of any of them gives a new directory and a fresh compilation;
this module names no package that defines kernels.
``NUMBA_CACHE_DIR`` (or ``MAGLEV_KERNEL_CACHE``) overrides the location. Kernels read module globals
only from kernel modules: numba freezes a global's value into the compiled code.
"""
from __future__ import annotations

import ast
import hashlib
import os
import sys
from pathlib import Path

import numba
from numba.core.dispatcher import Dispatcher

__all__ = ["kernel", "cache_dir"]

_digests: dict[str, bytes] = {}  # source file -> sha1 of its bytes (each file read once per process)


def _file_digest(path: str) -> bytes:
    if path not in _digests:
        _digests[path] = hashlib.sha1(Path(path).read_bytes()).digest()
    return _digests[path]


_imports: dict[str, tuple[str, ...]] = {}  # module name -> files of the modules it imports at its top


def _imported_files(module: str) -> tuple[str, ...]:
    """The source files of the modules `module` imports at its top level (already imported: they ran first)."""
    if module not in _imports:
        mod = sys.modules.get(module)
        path = getattr(mod, "__file__", None)
        found = set()
        if path and path.endswith(".py") and Path(path).is_file():
            package = mod.__package__ or ""
            for node in ast.parse(Path(path).read_bytes()).body:
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    base = node.module or ""
                    if node.level:
                        parts = package.split(".")
                        base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
                    names = [base] + [f"{base}.{a.name}" for a in node.names]
                else:
                    continue
                for name in names:
                    file = getattr(sys.modules.get(name), "__file__", None)
                    if file and file.endswith(".py"):
                        found.add(file)
        _imports[module] = tuple(sorted(found))
    return _imports[module]


def _dependency_files(func) -> list[str]:
    """The source files of `func`'s module, of the modules it imports, and the same for every kernel reachable
    through the module globals, sorted."""
    files, seen, todo = set(), set(), [func]
    while todo:
        f = todo.pop()
        if id(f) in seen:
            continue
        seen.add(id(f))
        code = getattr(f, "__code__", None)
        if code is not None and Path(code.co_filename).is_file():
            files.add(code.co_filename)
        files.update(_imported_files(getattr(f, "__module__", "") or ""))
        todo += [g.py_func for g in getattr(f, "__globals__", {}).values() if isinstance(g, Dispatcher)]
    return sorted(files)


def cache_dir(func=None) -> str:
    """The directory of a kernel's compiled cache (created by numba on the first compilation).

    Parameters
    ----------
    func : function, optional
        The kernel's plain-Python implementation; None: the base directory of all kernels.

    Returns
    -------
    str
        ``MAGLEV_KERNEL_CACHE`` or ``NUMBA_CACHE_DIR`` when set, else
        ``$XDG_CACHE_HOME/maglev/kernels/<hash>`` (``~/.cache`` without XDG_CACHE_HOME), the hash
        being that of numba's version and of the source files of `func`'s module, the modules it imports
        and those of every kernel it can call (the module docstring); without `func` the directory above
        those.
    """
    explicit = os.environ.get("MAGLEV_KERNEL_CACHE") or os.environ.get("NUMBA_CACHE_DIR")
    if explicit:
        return explicit
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "maglev" / "kernels"
    if func is None:
        return str(base)
    h = hashlib.sha1(numba.__version__.encode())
    for path in _dependency_files(func):
        h.update(Path(path).name.encode())
        h.update(_file_digest(path))
    return str(base / h.hexdigest()[:16])


def kernel(func):
    """Compile ``func`` as a kernel: numba nopython mode, cached on disk, no GIL, IEEE arithmetic.

    No fast-math: results are the same bits on every call path (a node, the in-process loop, a
    benchmark), and sums keep their written order.

    Parameters
    ----------
    func : function
        The plain-Python implementation (float64/int64 arrays and scalars, SI units).

    Returns
    -------
    numba dispatcher
        Compiled lazily on the first call for each argument type signature (or loaded from
        ``cache_dir(func)``); ``.py_func`` is ``func`` itself, with its docstring.
    """
    saved = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = cache_dir(func)  # numba's cache locator reads it when the dispatcher is made
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(func)
    finally:
        numba.config.CACHE_DIR = saved
