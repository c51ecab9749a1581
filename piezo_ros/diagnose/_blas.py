"""Single-threaded BLAS for the fit loop.

Why: the diagnosis makes thousands of small BLAS calls (8000 x 8 least squares, SVDs in the
trust-region steps); on a shared 2-core machine OpenBLAS threads only contend, measured 5-30x
slower than one thread.  The wheels' OpenBLAS libraries are asked for one thread (ctypes);
any failure leaves the defaults.
"""

from __future__ import annotations

import ctypes
import glob
import os

__all__ = ["single_thread_blas"]

_DONE = False
_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)


def single_thread_blas() -> None:
    """Limit numpy's and scipy's bundled OpenBLAS to one thread (once per process)."""
    global _DONE
    if _DONE or os.environ.get("PIEZO_DIAGNOSE_BLAS_THREADS") == "default":
        return
    _DONE = True
    import numpy
    import scipy

    for pkg in (numpy, scipy):
        base = os.path.dirname(os.path.dirname(str(pkg.__file__)))
        for path in glob.glob(os.path.join(base, f"{pkg.__name__}.libs", "*openblas*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for name in _SETTERS:
                fn = getattr(lib, name, None)
                if fn is not None:
                    fn(ctypes.c_int(1))
                    break
