"""Suite-wide settings, read before any test module imports numpy / CasADi: one BLAS / OpenMP
thread per process (the suite runs on pytest-xdist workers, one per core, see pyproject.toml;
a second BLAS thread per worker would only oversubscribe the cores, and IPOPT's path - so an
optimum at its 1e-8 tolerance - depends on the BLAS thread count, docs/sweep.md)."""

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
