"""The planner's numba decorator: ``@njit`` compiles a kernel once and caches it on disk.

Kernels release the GIL (``nogil``), so two threads can run them at once, and follow numpy's
error model (a division by zero gives inf or nan).  Where numba finds no
writable cache directory (a read-only install and home), ``cache=True`` fails when the function
is defined; the kernel is then compiled without the disk cache, in every process that uses it.
numba is imported here; only the planner's kernel modules import this one, and they are imported
inside the planner's functions (``import helmetcam`` does not load numba).
"""

from __future__ import annotations


def njit(fn=None, **options):
    """``numba.njit(cache=True, nogil=True, error_model="numpy", **options)``, usable as ``@njit``
    or ``@njit(...)``.  With numpy's error model a division by zero gives inf or nan (as in
    numpy) instead of raising, and the kernels skip the checks."""
    import numba
    options = {"nogil": True, "error_model": "numpy", **options}

    def wrap(f):
        try:
            return numba.njit(cache=True, **options)(f)
        except RuntimeError:                                     # "no locator available"
            return numba.njit(cache=False, **options)(f)
    return wrap(fn) if fn is not None else wrap
