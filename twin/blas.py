"""How many threads the linear-algebra library (OpenBLAS under numpy and scipy) may use.

The twin's matrices are small (a state of 6 to 18, Jacobians of a few parameters), so a
BLAS thread pool costs more than it gains: its threads spin after each call and take
the cores that a process pool's other workers, the live twin or the server need.
``config/cli.toml`` ``[compute] blas_threads`` says how many; the command line applies it
at its start and every process pool of the benchmarks in each of its workers.
"""

from __future__ import annotations

from twin.cli_settings import load_cli_settings


def limit_blas_threads(threads: int | None = None) -> None:
    """Let BLAS use ``threads`` threads in this process from now on (default: the
    configured ``blas_threads``); also usable as a process pool's ``initializer``."""
    from threadpoolctl import threadpool_limits

    if threads is None:
        threads = load_cli_settings()["compute"]["blas_threads"]
    threadpool_limits(limits=threads, user_api="blas")
