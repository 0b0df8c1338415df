"""numba for the package's compiled kernels: one switch (``DELTA_CONTROL_JIT=0``: every kernel on
its Python path), one decorator (``njit(cache=True)``: compiled once into numba's on-disk cache,
by ``make venv`` or at the first start), and a line that says which and why.

``nogil``: the model's kernels let go of the GIL while they run (the executor's validation
computes beside the loop); a kernel of the 5 kHz loop keeps it: a microsecond's release is a
chance for another thread to take the GIL and the loop to wait for it (a switch interval at worst).

A kernel is plain Python that numba also compiles (the same source: one copy of each equation);
where numba is missing, off or cannot compile, the Python function itself runs.  ``make venv``
compiles every kernel into the cache (``python -m delta_control.model.compiled``,
``python -m delta_control.control.pid``).
"""
from __future__ import annotations

import os


def jit_decorator(nogil: bool = True):
    """(numba's njit(cache=True, nogil=nogil), "numba X") or (None, why the Python path runs)."""
    if os.environ.get("DELTA_CONTROL_JIT", "1") == "0":
        return None, "DELTA_CONTROL_JIT=0"
    try:
        import numba
    except ImportError:
        return None, "numba does not import (pip install numba)"
    return numba.njit(cache=True, nogil=nogil), f"numba {numba.__version__}"


def compile_kernel(fn, *warm_args, nogil: bool = False):
    """(the compiled fn - called once with warm_args, so that it is compiled or loaded now, not in
    a loop - and "compiled by numba X"), or (fn itself, why not).  nogil=False: for the loop."""
    jit, why = jit_decorator(nogil)
    if jit is None:
        return fn, why
    try:
        k = jit(fn)
        k(*warm_args)
    except Exception as e:                       # no compiler, an unwritable cache, ...
        return fn, f"numba could not compile {fn.__name__} ({type(e).__name__}: {e})"
    return k, f"compiled by {why}"

