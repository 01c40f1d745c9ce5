"""The BLAS kernels are pinned where the CPU runs them (firmware_py/numerics.py), and a user's choice wins."""

from __future__ import annotations

import os
import subprocess
import sys

from firmware_py.numerics import PINNED_CORE, has_avx2_fma

CODE = "from firmware_py.numerics import pin_blas_kernels; print(pin_blas_kernels())"


def run(env: dict) -> str:
    return subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, check=True,
                          timeout=60).stdout.strip()


def test_the_kernels_are_pinned_on_a_cpu_that_runs_them() -> None:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    assert run(env) == (PINNED_CORE if has_avx2_fma() else "None")
    assert run({**env, "OPENBLAS_CORETYPE": "Zen"}) == "Zen"
