"""numba's `njit` for every compiled module of firmware_py and fcsim, with one start-up cost of numba's taken out.

The first compiled function a process runs makes numba check that SciPy's BLAS is there (compiled `@` and np.dot
call it) by importing scipy.linalg.cython_blas, and Python imports the whole scipy.linalg package before that
module: 0.3 s of CPU in every SITL process, campaign worker and command on these machines (docs/environment.md),
for a package the flight itself never uses. Importing this module first loads scipy.linalg.cython_blas on its own
(the package's __init__ skipped: the extension module needs nothing of it), so numba's check finds it loaded and
calls the same BLAS as before; the package proper is imported, as usual, by whatever asks for it later (the
controller design). Compiled modules take `njit` from here instead of from numba, so no process can miss this.

It also makes numba's cache loads lighter (defer_typing_refresh): loading a cached function refreshes numba's target
context (the lowering registries its code is linked against) but no longer its typing context too, whose
registries (the typing templates of every numpy and Python feature: 0.1 s of CPU at a process's first compiled
call) only a compile needs, and a compile refreshes both itself. A flight whose functions are all cached then never
loads them.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types

from numba import njit

__all__ = ["njit", "import_blas_alone", "defer_typing_refresh"]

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


def defer_typing_refresh() -> bool:
    """Let numba's cache loads (numba.core.caching.Cache.load_overload) refresh only the target context: its
    additional registries and the builtin lowering registry, as BaseContext.refresh does before it refreshes the
    typing context, which is left to the next compile (numba.core.compiler.CompilerBase refreshes both contexts
    before it types anything). Returns whether it applied: to numba's internals as this module knows them (numba
    0.68's; tests/test_jit.py checks them), with any others numba is left as it is."""
    from numba.core import caching, imputils

    cache = caching.Cache
    if getattr(cache.load_overload, "_fcsim_deferred", False):
        return True
    if not all(hasattr(cache, name) for name in ("_load_overload", "_guard_against_spurious_io_errors")):
        return False
    if not hasattr(imputils, "builtin_registry"):
        return False

    def load_overload(self, sig, target_context):  # numba's own, less the typing context's refresh
        target_context.load_additional_registries()
        target_context.install_registry(imputils.builtin_registry)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    load_overload._fcsim_deferred = True
    cache.load_overload = load_overload
    return True


defer_typing_refresh()
