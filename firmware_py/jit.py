"""numba's `njit` for every compiled module of firmware_py and fcsim, with one start-up cost of numba's taken out.

The first compiled function a process runs makes numba check that SciPy's BLAS is there (compiled `@` and np.dot
call it) by importing scipy.linalg.cython_blas, and Python imports the whole scipy.linalg package before that
module: 0.3 s of CPU in every SITL process, campaign worker and command on these machines (docs/environment.md),
for a package the flight itself never uses. Importing this module first loads scipy.linalg.cython_blas on its own
(the package's __init__ skipped: the extension module needs nothing of it), so numba's check finds it loaded and
calls the same BLAS as before; the package proper is imported, as usual, by whatever asks for it later (the
controller design). Compiled modules take `njit` from here instead of from numba, so no process can miss this.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types

from numba import njit

__all__ = ["njit", "import_blas_alone"]

BLAS_MODULE = "scipy.linalg.cython_blas"


def import_blas_alone() -> None:
    """Import BLAS_MODULE without its package's __init__; nothing to do once either is imported (numba's own
    import of the module then costs nothing more), or without SciPy (numba says so itself at the first `@`)."""
    package_name = BLAS_MODULE.rpartition(".")[0]
    if BLAS_MODULE in sys.modules or package_name in sys.modules:
        return
    try:
        spec = importlib.util.find_spec(package_name)  # imports scipy itself (cheap), not scipy.linalg
    except ModuleNotFoundError:
        return
    if spec is None or spec.submodule_search_locations is None:
        return
    placeholder = types.ModuleType(package_name)
    placeholder.__path__ = list(spec.submodule_search_locations)
    sys.modules[package_name] = placeholder
    try:
        importlib.import_module(BLAS_MODULE)
    except ImportError:
        pass  # numba's own import reports it
    finally:
        del sys.modules[package_name]  # `import scipy.linalg` then runs the package's __init__ as ever

import_blas_alone()
