"""The `fcsim_sitl` fixture (one fcsim instance on free ports per test) comes from fcsim.testing; BLAS kernels are
pinned before numpy loads, as the command line pins them (firmware_py/numerics.py)."""

from firmware_py.numerics import pin_blas_kernels

pin_blas_kernels()

pytest_plugins = ["fcsim.testing"]
