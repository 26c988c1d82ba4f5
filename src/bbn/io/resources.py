"""Resources checked before work (memory, free disk space) and the versions a result records."""

from __future__ import annotations

import os
import platform
import shutil
from pathlib import Path

import numpy as np

from .. import __version__

def format_bytes(n: float) -> str:
    """``1.5 GB``-style size (powers of 1000)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} PB"  # pragma: no cover


def available_memory() -> int:
    """Bytes of memory available to this process: ``MemAvailable`` of ``/proc/meminfo`` (else
    the physical memory), capped by a cgroup v2 ``memory.max`` limit when there is one."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):  # pragma: no cover
            return 1 << 62
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit.isdigit():
            avail = min(avail, int(limit))
    except OSError:
        pass
    return int(avail)


def check_memory(needed: float, what: str, remedy: str) -> None:
    """ValueError (one line, with the estimate) when `needed` bytes exceed `available_memory`."""
    have = available_memory()
    if needed > have:
        raise ValueError(f"{what} needs about {format_bytes(needed)} of memory but {format_bytes(have)} "
                         f"are available: {remedy}")


def check_room(directory: Path, needed: float, option: str = "--out") -> None:
    """ValueError naming `option` when `directory` has less than `needed` bytes free."""
    try:
        free = shutil.disk_usage(directory).free
    except OSError:
        return
    if needed > free:
        raise ValueError(f"`{option}` {directory} has {format_bytes(free)} free but the result needs up to "
                         f"{format_bytes(needed)}")



def package_versions() -> dict[str, str]:
    """Versions of Python and the numerical packages the results depend on."""
    import scipy

    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__, "bbn": __version__}

