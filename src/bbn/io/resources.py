"""Resources checked before work (memory, free disk space), and what a result records of the
code and machine that made it: package versions, the platform (`platform_info`) and the git
state of the code (`code_state`)."""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_info

from .. import __version__

#: What `code_state` counts as code: the files whose edits can change a result or its figures.
#: ``data/``, ``figures/`` and ``paper/`` are outputs (regenerating them dirties the tree, not the code).
CODE_PATHS = ("src", "notebooks", "environment.txt", "pyproject.toml")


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
        raise ValueError(
            f"{what} needs about {format_bytes(needed)} of memory but {format_bytes(have)} are available: {remedy}"
        )


def check_room(directory: Path, needed: float, option: str = "--out") -> None:
    """ValueError naming `option` when `directory` has less than `needed` bytes free."""
    try:
        free = shutil.disk_usage(directory).free
    except OSError:
        return
    if needed > free:
        raise ValueError(
            f"`{option}` {directory} has {format_bytes(free)} free but the result needs up to {format_bytes(needed)}"
        )


def package_versions() -> dict[str, str]:
    """Versions of Python and the numerical packages the results depend on."""
    import scipy

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "bbn": __version__,
    }


def cpu_model() -> str | None:
    """The CPU's model name: ``model name`` of ``/proc/cpuinfo`` (Linux on x86-64), else
    ``sysctl machdep.cpu.brand_string`` (macOS), else `platform.processor` (None when empty)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model") and value.strip():  # "Model": Linux on some arm64 boards
                return value.strip()
    except OSError:
        pass
    if platform.system() == "Darwin":
        try:
            out = subprocess.run(
                ["sysctl", "-n", "machdep.cpu.brand_string"], capture_output=True, text=True, timeout=10
            ).stdout.strip()
            if out:
                return out
        except (OSError, subprocess.SubprocessError):
            pass
    return platform.processor() or None


def blas_info() -> list[dict[str, Any]]:
    """Each BLAS library loaded in this process (numpy's; SciPy's once its linear algebra loaded), as
    `threadpoolctl.threadpool_info` reports it: file name, implementation (``internal_api``),
    version, the kernel it chose for this CPU (``architecture``, OpenBLAS's core type) and threads.

    The kernel is why two machines may differ in the last bits of a linear solve: OpenBLAS picks
    its kernels by CPU at load time (``OPENBLAS_CORETYPE`` overrides it)."""
    return [
        {
            "library": Path(lib.get("filepath") or "").name or None,
            "internal_api": lib.get("internal_api"),
            "version": lib.get("version"),
            "architecture": lib.get("architecture"),
            "threading_layer": lib.get("threading_layer"),
            "num_threads": lib.get("num_threads"),
        }
        for lib in threadpool_info()
        if lib.get("user_api") == "blas"
    ]


def platform_info() -> dict[str, Any]:
    """The machine a result was computed on: CPU model, architecture, operating system, C library
    (its libm computes numpy's exp and log), the BLAS libraries (`blas_info`) and numpy's version."""
    try:
        os_release = platform.freedesktop_os_release().get("PRETTY_NAME")
    except (OSError, AttributeError):
        os_release = None
    libc = " ".join(platform.libc_ver()).strip() or None
    return {
        "cpu": cpu_model(),
        "machine": platform.machine() or None,
        "os": f"{platform.system()} {platform.release()}",
        "os_release": os_release,
        "libc": libc,
        "blas": blas_info(),
        "numpy": np.__version__,
    }


def _git(root: str, *args: str) -> str:
    return subprocess.run(
        ["git", "-C", root, *args], capture_output=True, text=True, timeout=10, check=True
    ).stdout.strip()


def code_state(root: str | Path) -> dict[str, Any]:
    """``{"git_commit": HEAD sha, "code_dirty": bool}`` of the git repository whose top folder is
    `root`; both None when `root` is not the top of a git repository (a folder inside someone else's
    repository is not this one) or git is missing.

    ``code_dirty``: whether the code (`CODE_PATHS`) differs from HEAD: a tracked file changed
    (staged or not), or a file that is neither tracked nor ignored was added there (a new module
    changes the engine as much as an edited one).  Outputs (``data/``, ``figures/``, ``paper/``)
    do not count, so a tree dirtied by regenerating them still names the commit that made them."""
    root = str(Path(root).resolve())
    try:
        if Path(_git(root, "rev-parse", "--show-toplevel")).resolve() != Path(root):
            return {"git_commit": None, "code_dirty": None}
        head = _git(root, "rev-parse", "HEAD")
        changes = _git(root, "status", "--porcelain", "--", *CODE_PATHS)
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "code_dirty": None}
    return {"git_commit": head, "code_dirty": bool(changes)}


def provenance(root: str | Path) -> dict[str, Any]:
    """What every sidecar records of where it came from: ``versions`` (`package_versions`), the
    code's ``git_commit`` and ``code_dirty`` (`code_state` of `root`) and ``platform`` (`platform_info`)."""
    return {"versions": package_versions(), **code_state(root), "platform": platform_info()}
