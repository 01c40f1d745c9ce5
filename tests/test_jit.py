"""firmware_py.jit: a process's first compiled function finds SciPy's BLAS loaded without the scipy.linalg package
(0.3 s a process), computes with it as before, and the package imports as usual afterwards; cached functions load
without numba's typing registries, and a function compiled afterwards types and runs as ever. With numba's JIT
(FCSIM_AOT=0): the ahead-of-time build is tests/test_aot.py's."""

from __future__ import annotations

import os
import subprocess
import sys

JIT = {**os.environ, "FCSIM_AOT": "0"}

CODE = """
import sys
import numpy as np
from firmware_py.control.attitude import _attitude_torque  # compiled, with `@`: it calls BLAS
R, rate = np.eye(3), np.array([0.1, -0.2, 0.3])
R_des = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
torque = _attitude_torque(R, rate, R_des, np.diag([0.003, 0.003, 0.005]), np.ones(3), np.ones(3))
loaded_without_package = "scipy.linalg.cython_blas" in sys.modules and "scipy.linalg" not in sys.modules
import scipy.linalg
from scipy.linalg import cython_blas  # the module loaded before
expected = np.diag([0.003, 0.003, 0.005]) @ (-0.5 * np.array([0.0, 0.0, -2.0]) - rate) + np.cross(
    rate, np.diag([0.003, 0.003, 0.005]) @ rate)
print(loaded_without_package, np.allclose(torque, expected, rtol=0, atol=1e-15),
      cython_blas is sys.modules["scipy.linalg.cython_blas"], float(scipy.linalg.det(2 * np.eye(3))))
"""


def test_blas_is_loaded_alone_and_scipy_linalg_still_imports() -> None:
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=300, check=True,
                         env=JIT)
    assert out.stdout.split() == ["True", "True", "True", "8.0"], out.stdout + out.stderr


DEFERRED = """
import sys
import numpy as np
from firmware_py import jit
from fcsim.physics import dynamics
R = dynamics.rotation_matrix(np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0]))  # cached: loaded, not compiled
typing = dynamics.rotation_matrix.targetdescr.typing_context
typing_loaded = len(typing._registries)
loaded_from_cache = dynamics.rotation_matrix.stats.cache_hits
@jit.njit  # a compile after the loads: it calls the loaded function and types numpy features
def tilt(q):
    return np.degrees(np.arccos(dynamics.rotation_matrix(q)[2, 2])) + np.linalg.norm(q) * 0.0
compiled_ok = abs(tilt(np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0])) - np.degrees(0.6)) < 1e-12
print(jit.defer_typing_refresh(), sum(loaded_from_cache.values()) > 0, typing_loaded, len(typing._registries),
      abs(R[2, 2] - np.cos(0.6)) < 1e-15, compiled_ok)
"""


def test_cached_functions_load_without_the_typing_registries_and_a_later_compile_still_types() -> None:
    warm = subprocess.run([sys.executable, "-c", "from fcsim.physics import dynamics; import numpy as np; "
                           "dynamics.rotation_matrix(np.array([1.0, 0.0, 0.0, 0.0]))"], capture_output=True,
                          text=True, timeout=300, check=True, env=JIT)  # the cache holds rotation_matrix now
    out = subprocess.run([sys.executable, "-c", DEFERRED], capture_output=True, text=True, timeout=300, check=True,
                         env=JIT)
    applied, from_cache, registries_at_load, registries_after_compile, value_ok, compiled_ok = out.stdout.split()
    assert (applied, from_cache, value_ok, compiled_ok) == ("True", "True", "True", "True"), out.stdout + warm.stderr
    assert int(registries_at_load) < int(registries_after_compile), out.stdout  # typing refreshed by the compile
