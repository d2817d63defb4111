"""One thread per process for the numerical libraries (OpenBLAS, MKL, OpenMP).

kinecal's dense algebra is small (Jacobians of a few thousand rows by a few dozen columns,
normal matrices of a few dozen), where BLAS threads bring nothing and, on a loaded machine,
spin: one 27 × 27 ``eigh`` took 31 ms with OpenBLAS's threads on a busy 2-core machine and
0.28 ms on one thread (bench/README.md). Parallelism comes from processes instead (the job pool,
Celery workers). The variables must be set before numpy is first imported; a value the user set
is kept.
"""

from __future__ import annotations

from collections.abc import MutableMapping

#: The thread-count variables of OpenMP, OpenBLAS and MKL.
BLAS_THREAD_VARIABLES: tuple[str, ...] = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
)


def single_threaded(env: MutableMapping[str, str]) -> None:
    """Set every :data:`BLAS_THREAD_VARIABLES` to ``"1"`` in ``env`` where it is not set."""
    for variable in BLAS_THREAD_VARIABLES:
        env.setdefault(variable, "1")
