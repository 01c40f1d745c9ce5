"""firmware_py.jit: a process's first compiled function finds SciPy's BLAS loaded without the scipy.linalg package
(0.3 s a process), computes with it as before, and the package imports as usual afterwards."""

from __future__ import annotations

import subprocess
import sys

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
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.split() == ["True", "True", "True", "8.0"], out.stdout + out.stderr
