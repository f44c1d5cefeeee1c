"""The planner's numba decorator: ``@njit`` compiles a kernel once and caches it on disk.

Kernels release the GIL (``nogil``), so two threads can run them at once, and follow numpy's
error model (a division by zero gives inf or nan).  They are compiled with the fast-math flags
that leave inf and NaN alone (``FASTMATH``: fused multiply-adds, reassociation, reciprocals, no
signed zeros): the kernels mark "none" with inf and NaN and test for them, so ``nnan`` and
``ninf`` stay off.  Results move by rounding only (same-run A/B on the bench helmets: about 5 %
faster a plan, every quality figure the same to the digits the bench prints).  numba's disk cache
does not see a change of flags: a kernel compiled before the change is loaded as it was until its
source file changes (or ``__pycache__`` is cleared).  Where numba finds no
writable cache directory (a read-only install and home), ``cache=True`` fails when the function
is defined; the kernel is then compiled without the disk cache, in every process that uses it.
numba is imported here; only the planner's kernel modules import this one, and they are imported
inside the planner's functions (``import helmetcam`` does not load numba).

``@njit(leaf=True)`` marks a per-point helper (a closest point on a triangle, a walk step, a grid
search): it takes arrays, returns scalars and allocates nothing, so it is compiled without numba's
reference counting (numba's ``_nrt=False``).  With the counting on, every call increfs and decrefs
each array it unpacks from the kernel-data tuples, through a call into numba's runtime: the walk
over the mesh spent 60 % of its time there (146 -> 60 ns a walk on one face).  A leaf must not
return or keep an array (nothing would own it): numba refuses to compile one that allocates, but
not one that returns an argument array, so that rule is the author's (no leaf here does).  A
numba without the option compiles leaves with the counting (slower, the same results).
"""

from __future__ import annotations

FASTMATH = ("contract", "reassoc", "arcp", "nsz", "afn")    # (not "nnan", "ninf")


def njit(fn=None, leaf: bool = False, **options):
    """``numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH, **options)``, usable as ``@njit``
    or ``@njit(...)``.  With numpy's error model a division by zero gives inf or nan (as in
    numpy) instead of raising, and the kernels skip the checks.  leaf: no reference counting
    (see the module docstring)."""
    import numba
    options = {"nogil": True, "error_model": "numpy", "fastmath": set(FASTMATH), **options}
    if leaf and _has_nrt_option():
        options["_nrt"] = False

    def wrap(f):
        try:
            return numba.njit(cache=True, **options)(f)
        except RuntimeError:                                     # "no locator available"
            return numba.njit(cache=False, **options)(f)
    return wrap(fn) if fn is not None else wrap


def _has_nrt_option() -> bool:
    """Whether this numba takes the (private) ``_nrt`` compile option."""
    try:
        from numba.core.cpu import CPUTargetOptions
    except ImportError:
        return False
    return hasattr(CPUTargetOptions, "_nrt")
