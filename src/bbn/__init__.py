"""Bellmanian Bandit Network (Bureau & Sebag, 2014): a reproduction artifact.

The layers, from the bottom up (each imports only the layers below it):
`io` (data files, hashes, paths) <- `world` (MDP arrays and planners, the grid world, the
change schedules, the successor-slot worlds) <- `agents` (the agent registry, BBN and the
baselines, the paper's equations) <- `engine` (the one run loop, the experiments, the scaling
timings) <- `analysis` (statistics, claims, sweeps, sensitivity, cross-validation) <- `report`
(figures, notebook executor, benchmark).  On top: `pipeline` (the data steps), `cli`, `__main__`.
"""

import os
import signal
import sys
import threading

__version__ = "0.1.0"


def exit_on_interrupt(prog: str) -> None:
    """Until the command's `main` restores the default handler: Ctrl-C (while the heavy
    modules load) prints one line and exits 130 (nothing has been written yet)."""

    def handler(signum, frame):  # noqa: ARG001
        sys.stderr.write(f"{prog}: interrupted (no partial file was written)\n")
        sys.stderr.flush()
        os._exit(130)

    signal.signal(signal.SIGINT, handler)


def default_interrupt() -> None:
    """Ctrl-C raises KeyboardInterrupt again (for the commands' own handling)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
