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
kernel would survive a change of ``plate.py``. The cache therefore lives in a directory named by a
hash of every module that defines kernels (:data:`KERNEL_PACKAGES`, files containing
``@kernel``): any change gives a new directory and a fresh compilation. ``NUMBA_CACHE_DIR`` (or
``MAGLEV_KERNEL_CACHE``) overrides the location. Kernels read module globals only from kernel
modules: numba freezes a global's value into the compiled code.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

import numba

__all__ = ["kernel", "cache_dir", "KERNEL_PACKAGES"]

#: The packages whose modules may define kernels (looked up, not imported, to hash their sources).
KERNEL_PACKAGES = ("maglev_control", "maglev_plant_sim", "maglev_bringup")
_MARKER = "@" + "kernel"


def _kernel_sources() -> list[Path]:
    files = []
    for name in KERNEL_PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            continue
        for root in spec.submodule_search_locations:
            files += sorted(p for p in Path(root).rglob("*.py") if _MARKER in p.read_text(errors="replace"))
    return files


def _source_hash() -> str:
    h = hashlib.sha1(numba.__version__.encode())
    for path in _kernel_sources():
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> str:
    """The directory of the compiled kernels' cache (created by numba on the first compilation).

    Returns
    -------
    str
        ``MAGLEV_KERNEL_CACHE`` or ``NUMBA_CACHE_DIR`` when set, else
        ``$XDG_CACHE_HOME/maglev/kernels/<hash>`` (``~/.cache`` without XDG_CACHE_HOME), the hash
        being that of numba's version and of every module of :data:`KERNEL_PACKAGES` that defines
        kernels.
    """
    explicit = os.environ.get("MAGLEV_KERNEL_CACHE") or os.environ.get("NUMBA_CACHE_DIR")
    if explicit:
        return explicit
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "maglev" / "kernels"
    return str(base / _source_hash())


numba.config.CACHE_DIR = cache_dir()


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
        :func:`cache_dir`); ``.py_func`` is ``func`` itself, with its docstring.
    """
    return numba.njit(cache=True, nogil=True, error_model="numpy")(func)
