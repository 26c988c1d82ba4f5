"""Bellmanian Bandit Network (Bureau & Sebag, 2014): a reproduction artifact.

The modules, from the bottom up: `mdp` (arrays, planning), `gridworld` (the world),
`schedules` (changes), `equations` (the paper's equations), `agents`, `runner`
(the one run loop), `io` (data files), `cli`.
"""

__version__ = "0.1.0"


def _exit_on_interrupt(prog: str) -> None:
    """Until the command's `main` restores the default handler: Ctrl-C (while the heavy
    modules load) prints one line and exits 130 (nothing has been written yet)."""
    import os
    import signal
    import sys

    def handler(signum, frame):  # noqa: ARG001
        sys.stderr.write(f"{prog}: interrupted (no partial file was written)\n")
        sys.stderr.flush()
        os._exit(130)

    signal.signal(signal.SIGINT, handler)


def _default_interrupt() -> None:
    """Ctrl-C raises KeyboardInterrupt again (for the commands' own handling)."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
