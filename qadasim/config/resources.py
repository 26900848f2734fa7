"""Memory checks before large allocations: an estimate against what this machine has free.

:func:`check_memory` raises :class:`~qadasim.errors.ResourceError` with the estimate, what is
available and the option that changes it, so a run fails in a second instead of after minutes
(or with the kernel's OOM kill). The budget is ``QADASIM_MEMORY_FRACTION`` (default 0.8) of the
memory available now (``MemAvailable`` of /proc/meminfo, else the physical memory), or
``QADASIM_MEMORY_BYTES`` when set.
"""
from __future__ import annotations

import os

from ..errors import ResourceError

__all__ = ["available_bytes", "memory_budget", "check_memory", "fmt_bytes", "cpu_count", "max_workers", "check_workers",
           "WORKER_BYTES", "WORKERS_PER_CPU"]

#: memory of one Dask process worker (an interpreter with numpy, pandas, the signal chain) [bytes]
WORKER_BYTES = 250 * 2**20
#: single-threaded process workers per CPU beyond which they only queue behind each other [-]
WORKERS_PER_CPU = 2


def available_bytes() -> int:
    """Memory available to a new allocation now [bytes]."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 8 * 2**30


def memory_budget() -> int:
    """Bytes one run may allocate [bytes] (module docstring)."""
    env = os.environ.get("QADASIM_MEMORY_BYTES")
    if env:
        return int(float(env))
    frac = float(os.environ.get("QADASIM_MEMORY_FRACTION", "0.8"))
    return int(frac * available_bytes())


def fmt_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def check_memory(need: float, what: str, fix: str) -> None:
    """Refuse an allocation of about ``need`` bytes for ``what`` above the budget; ``fix`` names the
    option to change (e.g. ``"lower --samples"``)."""
    budget = memory_budget()
    if need > budget:
        raise ResourceError(f"{what} needs about {fmt_bytes(need)} of memory, more than the "
                            f"{fmt_bytes(budget)} available; {fix}")


def cpu_count() -> int:
    """CPUs this process may run on (its affinity, not the machine's count) [-]."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def max_workers() -> int:
    """Most local process workers worth starting: ``WORKERS_PER_CPU`` per CPU, and no more than the
    memory budget holds at ``WORKER_BYTES`` each (never below 1) [-]."""
    return max(1, min(WORKERS_PER_CPU * cpu_count(), memory_budget() // WORKER_BYTES))


def check_workers(workers: int) -> None:
    """ResourceError when ``workers`` local processes exceed :func:`max_workers`: 1024 workers on a
    laptop would ask for 250 GiB and start for minutes before failing."""
    cap = max_workers()
    if workers > cap:
        raise ResourceError(f"workers: {workers} is more than this machine runs usefully: at most {cap} "
                            f"({WORKERS_PER_CPU} per CPU of the {cpu_count()} this process may use, "
                            f"≈ {fmt_bytes(WORKER_BYTES)} each of {fmt_bytes(memory_budget())} free); "
                            "lower --workers or give a --scheduler")
