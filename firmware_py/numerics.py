"""Numerics that must be the same on every machine: the BLAS kernels.

OpenBLAS picks its matrix kernels for the CPU it runs on, and kernels for different CPUs round differently: the
same flight on another machine would differ in its last bits (measured: the paper's trajectories change with
OPENBLAS_CORETYPE=Sandybridge). `pin_blas_kernels()`, called before numpy is imported, pins the Haswell kernels on
every x86-64 CPU that can run them (AVX2 and FMA: Intel since 2013, AMD since 2017), so lockstep runs, campaign
rows and the stored trajectory hashes are the same on the development machines, CI and a Dask cluster. A user's
own OPENBLAS_CORETYPE wins.
"""

from __future__ import annotations

import os
import platform

PINNED_CORE = "Haswell"


def pin_blas_kernels() -> str | None:
    """Set OPENBLAS_CORETYPE (if unset) where the CPU runs the pinned kernels; returns the value in force."""
    if "OPENBLAS_CORETYPE" not in os.environ and platform.machine() in ("x86_64", "AMD64") and has_avx2_fma():
        os.environ["OPENBLAS_CORETYPE"] = PINNED_CORE
    return os.environ.get("OPENBLAS_CORETYPE")


def has_avx2_fma() -> bool:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return {"avx2", "fma"} <= flags
    except OSError:
        pass
    return False
