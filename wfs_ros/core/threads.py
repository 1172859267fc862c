"""How many threads the compiled LP kernels use (numba's thread pool; per calling thread)."""

from __future__ import annotations

import os

import numba

#: numba's thread pool size (``NUMBA_NUM_THREADS``)
POOL: int = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def default_lp_threads() -> int:
    """Every core the process may use but one, which the node's executor and the DDS threads
    need (at least 1, at most numba's pool): a parallel kernel whose threads wait for a busy core
    is slower than one thread."""
    return max(1, min(available_cores() - 1, POOL))


def set_lp_threads(n: int) -> int:
    """The LP kernels called from this thread use ``n`` threads (0: :func:`default_lp_threads`);
    returns the count set.  Raises ValueError beyond numba's pool (``NUMBA_NUM_THREADS``)."""
    n = int(n)
    if n < 0:
        raise ValueError(f"lp_threads must be >= 0 (0: every core), got {n}")
    if n == 0:
        n = default_lp_threads()
    limit = POOL
    if n > limit:
        raise ValueError(f"lp_threads {n} exceeds numba's thread pool of {limit} (NUMBA_NUM_THREADS)")
    numba.set_num_threads(n)
    return n
