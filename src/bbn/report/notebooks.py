"""Execute the notebooks: ``python -m bbn.report.notebooks [--quick] [--out DIR] [--jobs N] NOTEBOOK...``.

A notebook has one code cell tagged ``parameters`` holding ``QUICK = False`` and
``OUT = None``.  `execute` runs it top to bottom in a kernel of *this* interpreter
(``sys.executable -m ipykernel_launcher``, whatever kernelspecs are installed),
with a cell injected right after the parameters cell that sets ``QUICK`` and ``OUT``.

Where things go:

- ``quick=False, out=None``: the notebook computes into the project's ``data/`` and
  ``figures/`` and is written back in place with its outputs (what ``make figures``
  does), so a reader sees every figure without running anything;
- ``out=DIR``: data, figures and the executed notebook go to ``DIR/data``,
  ``DIR/figures`` and ``DIR/notebooks`` (the project's files are not touched);
- ``quick=True`` without `out`: as ``out=build/quick`` (quick numbers never overwrite
  the committed ones).

Each kernel talks over socket files in a temporary folder of its own (`_kernel_manager`): executions
running at once, in one process or in several, never contend for a port.

Outputs are stable: no execution timestamps, and the injected cell is not kept in a
notebook written in place (a copy under `out` keeps it), so re-running unchanged code
rewrites identical files.
"""

from __future__ import annotations

if __name__ == "__main__":  # python -m bbn.report.notebooks: Ctrl-C while the imports below load
    from .. import exit_on_interrupt

    exit_on_interrupt("bbn.report.notebooks")

import argparse
import copy
import shutil
import signal
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NoReturn, Sequence, cast

from .. import default_interrupt, io

__all__ = [
    "execute",
    "inject_parameters",
    "output_dirs",
    "output_root",
    "NotebookError",
    "main",
    "read_notebook",
    "check_outputs",
]

#: Tag of the cell holding the defaults, and of the cell that overrides them.
PARAMETERS_TAG = "parameters"
INJECTED_TAG = "injected-parameters"
_KERNEL_NAME = "bbn-this-interpreter"


def output_root(quick: bool, out: str | Path | None) -> Path | None:
    """The output folder of a run: `out`; ``bbn.io.paths().quick`` for a quick run without `out`
    (``build/`` is not committed); None (the project's own folders) otherwise."""
    if out is not None:
        return Path(out)
    return io.paths().quick if quick else None


def output_dirs(quick: bool, out: str | Path | None) -> tuple[Path, Path]:
    """``(data_dir, figures_dir)`` a notebook writes to (`bbn.io.output_dirs` of `output_root`).

    >>> output_dirs(False, None) == (io.paths().data, io.paths().figures)
    True
    >>> output_dirs(False, "/tmp/x")[1].as_posix()
    '/tmp/x/figures'
    """
    return io.output_dirs(output_root(quick, out))


class NotebookError(RuntimeError):
    """A notebook failed: which one, which cell (1-based, in the file) and why."""

    def __init__(self, path: Path, cell: int | None, source: str, reason: str) -> None:
        self.path, self.cell, self.source, self.reason = Path(path), cell, source, reason
        where = f"cell {cell}" if cell is not None else "before any cell ran"
        first = source.strip().splitlines()[0] if source.strip() else ""
        first = first[:57] + "..." if len(first) > 60 else first
        super().__init__(f"{path}: {where}" + (f" ({first})" if first else "") + f": {reason}")


def _tags(cell: Any) -> list[str]:
    return list(cell.get("metadata", {}).get("tags", []))


def inject_parameters(nb, quick: bool, out: str | Path | None):
    """A copy of `nb` with a cell setting ``QUICK`` and ``OUT`` right after the ``parameters`` cell.

    Cells injected by an earlier run are dropped first.  Raises ValueError when no
    cell is tagged ``parameters``.
    """
    import nbformat

    nb = copy.deepcopy(nb)
    nb.cells = [c for c in nb.cells if INJECTED_TAG not in _tags(c)]
    where = [i for i, c in enumerate(nb.cells) if PARAMETERS_TAG in _tags(c)]
    if not where:
        raise ValueError(f"the notebook has no cell tagged `{PARAMETERS_TAG}` (QUICK = False, OUT = None)")
    cell = nbformat.v4.new_code_cell(
        f"# Parameters injected by bbn.report.notebooks\nQUICK = {bool(quick)!r}\n"
        f"OUT = {None if out is None else str(out)!r}",
        metadata={"tags": [INJECTED_TAG]},
    )
    cell["id"] = INJECTED_TAG  # a fixed id: no random ids in written files
    nb.cells.insert(where[0] + 1, cell)
    return nb


def _stable(nb, keep_injected: bool = False):
    """Drop what changes from one execution to the next (timestamps), merge the consecutive
    stream outputs of a cell (how the kernel splits printed text depends on timing) and, unless
    `keep_injected`, drop the injected cell (renumbering the execution counts)."""
    if not keep_injected:
        nb.cells = [c for c in nb.cells if INJECTED_TAG not in _tags(c)]
    count = 0
    for cell in nb.cells:
        cell.get("metadata", {}).pop("execution", None)
        if cell.cell_type == "code":
            cell["outputs"] = _merged_streams(cell.get("outputs", []))
        if cell.cell_type == "code" and cell.get("execution_count") is not None:
            count += 1  # renumber without the dropped cell: 1, 2, 3, ...
            cell["execution_count"] = count
            for output in cell.get("outputs", []):
                if "execution_count" in output:
                    output["execution_count"] = count
    nb.metadata.pop("papermill", None)
    return nb


def _merged_streams(outputs: list) -> list:
    """`outputs` with each run of stream outputs to the same stream (stdout, stderr) as one."""
    merged: list = []
    for output in outputs:
        last = merged[-1] if merged else None
        if (
            output.get("output_type") == "stream"
            and last is not None
            and last.get("output_type") == "stream"
            and last.get("name") == output.get("name")
        ):
            last["text"] = _text(last["text"]) + _text(output["text"])
        else:
            merged.append(output)
    return merged


def _text(text: str | list[str]) -> str:
    return text if isinstance(text, str) else "".join(text)


def _kernel_manager(sockets: Path | None = None):
    """A kernel manager whose only kernelspec is this interpreter running ipykernel; with `sockets` (a
    folder of this kernel alone) its channels are IPC files there, not TCP ports: those are picked by
    binding and releasing them before the kernel binds them, so two processes can pick the same one
    (``ZMQError: Address already in use``).  Where zmq has no IPC (Windows) or the path is too long: TCP."""
    import zmq
    from jupyter_client import AsyncKernelManager
    from jupyter_client.kernelspec import KernelSpec, KernelSpecManager

    class ThisInterpreter(KernelSpecManager):
        def get_kernel_spec(self, kernel_name: str) -> KernelSpec:
            return KernelSpec(
                argv=[sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                display_name=f"Python ({sys.executable})",
                language="python",
                name=kernel_name,
                metadata={"supported_encryption": ["curve"]},
            )  # as ipykernel's own kernelspec

    usable = sockets is not None and zmq.has("ipc") and len(str(sockets)) < 90  # a socket path has <= 107 bytes
    ipc = dict(transport="ipc", ip=str(Path(cast(Path, sockets)) / "kernel")) if usable else {}  # usable: not None
    return AsyncKernelManager(
        kernel_name=_KERNEL_NAME,
        kernel_spec_manager=ThisInterpreter(),
        transport_encryption="auto" if zmq.has("curve") else "disabled",  # CurveZMQ keys when pyzmq has them
        **ipc,
    )


def read_notebook(path: str | Path):
    """The notebook at `path` (nbformat v4), checked to hold a ``parameters`` cell.

    Raises ValueError (one line, naming the file) when it is missing, is not a Jupyter
    notebook (not JSON, ``{}``, an invalid structure) or has no ``parameters`` cell.
    """
    import nbformat

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"`NOTEBOOK` {path} does not exist")
    try:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
    except Exception as exc:  # NotJSONError, ValidationError, UnicodeDecodeError, KeyError ...
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        first = first[:97] + "..." if len(first) > 100 else first
        raise ValueError(f"`NOTEBOOK` {path} is not a Jupyter notebook ({type(exc).__name__}: {first})") from None
    if not any(PARAMETERS_TAG in _tags(c) for c in nb.cells):
        raise ValueError(f"`NOTEBOOK` {path} has no cell tagged `{PARAMETERS_TAG}` (QUICK = False, OUT = None)")
    return nb


def check_outputs(paths: Sequence[str | Path], quick: bool, out: str | Path | None) -> None:
    """Before any notebook runs: every folder a run writes (data, figures, executed notebooks)
    can be written (ValueError naming `--out`, or the notebook's folder when written in place)."""
    if out is not None and not str(out).strip():
        raise ValueError("`--out` must not be empty")
    root = output_root(quick, out)
    data_dir, fig_dir = output_dirs(quick, out)
    option = "--out" if out is not None else "data/figures"
    for folder in (data_dir, fig_dir):
        io.check_writable(folder, option)
    for folder in [root / "notebooks"] if root is not None else [Path(p).resolve().parent for p in paths]:
        io.check_writable(folder, "--out" if root is not None else "NOTEBOOK")


def execute(path: str | Path, *, quick: bool = False, out: str | Path | None = None, timeout: int = 600):
    """Execute notebook `path` and write it with its outputs (see the module docstring for where).

    Parameters
    ----------
    path : the ``.ipynb`` file.
    quick : run the quick preset (``QUICK = True``).
    out : output folder (data, figures and the executed notebook); None: the project's.  A
        relative folder is relative to the working directory of this call (the kernel runs in
        the notebook's folder, so it is given the absolute path).
    timeout : seconds a single cell may run.

    Returns
    -------
    nbformat.NotebookNode
        The executed notebook, as written.

    Raises
    ------
    NotebookError
        When a cell fails (or the kernel dies or a cell times out), naming the notebook
        and the cell.  A notebook written in place is then left as it was.
    """
    path = Path(path)
    out = None if out is None else Path(out).resolve()  # the kernel's working directory is the notebook's
    source = read_notebook(path)
    try:
        nb = inject_parameters(source, quick, out)
    except ValueError as exc:
        raise NotebookError(path, None, "", str(exc)) from None
    root = output_root(quick, out)
    target = path if root is None else root / "notebooks" / path.name
    current: dict[str, Any] = {"index": None}

    def on_cell_start(cell: Any, cell_index: int, **_: Any) -> None:
        current["index"] = cell_index

    sockets = Path(tempfile.mkdtemp(prefix="bbn-kernel-"))  # this kernel's alone (`_kernel_manager`)
    client = _client(nb, path, timeout, on_cell_start, sockets)
    interrupted = _Interrupts()
    try:
        client.execute(cleanup_kc=True)
    except Exception as exc:  # CellExecutionError, CellTimeoutError, DeadKernelError, kernel start failures
        # Ctrl-C while a cell runs: nbclient's own SIGINT handler shuts the kernel down (it records
        # `_async_cleanup_kernel_future`), and the cell then fails with DeadKernelError or an
        # AssertionError of the second cleanup; outside the event loop our handler saw it.  No public
        # API of nbclient says its handler fired (the handler is a closure in `async_setup_kernel`
        # that only sets this attribute; no hook runs): a test pins the attribute to the version
        if interrupted() or getattr(client, "_async_cleanup_kernel_future", None) is not None:
            raise KeyboardInterrupt from None
        if target != path:  # keep the partial notebook next to the other outputs, for debugging
            _write(_stable(nb, keep_injected=True), target)
        raise _cell_error(path, nb, current["index"], exc) from exc
    finally:
        interrupted.restore()
        shutil.rmtree(sockets, ignore_errors=True)
    if interrupted() or getattr(client, "_async_cleanup_kernel_future", None) is not None:
        raise KeyboardInterrupt
    _stable(nb, keep_injected=target != path)  # a copy elsewhere shows the parameters it ran with
    _write(nb, target)
    return nb


def _client(nb, path: Path, timeout: int, on_cell_start, sockets: Path | None = None):
    """The `nbclient.NotebookClient` of one execution: a fresh kernel in the notebook's folder."""
    from nbclient import NotebookClient

    return NotebookClient(
        nb,
        km=_kernel_manager(sockets),
        timeout=timeout,
        allow_errors=False,
        record_timing=False,
        resources={"metadata": {"path": str(path.parent.resolve())}},  # the kernel's working directory
        extra_arguments=["--HistoryManager.hist_file=:memory:"],  # no shared history database
        on_cell_start=on_cell_start,
        shutdown_kernel="immediate",  # every cell has finished: nothing to wait for
    )


def _cell_error(path: Path, nb, i: int | None, exc: Exception) -> NotebookError:
    """The `NotebookError` of cell `i` of the executed `nb`, numbered as in the file (no injected cell)."""
    file_index, k = [], 0
    for cell in nb.cells:
        injected = INJECTED_TAG in _tags(cell)
        file_index.append(None if injected else k + 1)
        k += not injected
    cell = nb.cells[i] if i is not None else None
    return NotebookError(
        path, file_index[i] if i is not None else None, cell.source if cell is not None else "", _reason(exc)
    )


class _Interrupts:
    """Records a SIGINT while a notebook runs (and raises KeyboardInterrupt as Python does),
    so that whatever the event loop or the kernel turn it into is reported as an interrupt."""

    def __init__(self) -> None:
        self.seen = False
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame) -> None:  # noqa: ARG002
        self.seen = True
        raise KeyboardInterrupt

    def __call__(self) -> bool:  # was a SIGINT seen?
        return self.seen

    def restore(self) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
            self.previous = None


def _reason(exc: Exception) -> str:
    """One line saying why a cell failed."""
    ename, evalue = getattr(exc, "ename", None), getattr(exc, "evalue", None)
    if ename:
        first = str(evalue or "").strip().splitlines()
        return f"{ename}: {first[0]}" if first else str(ename)
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _write(nb, target: Path) -> None:
    import nbformat

    text = nbformat.writes(nb)
    io.atomic_write_text(target, text if text.endswith("\n") else text + "\n")


def _parser() -> argparse.ArgumentParser:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints usage too)
            print(f"bbn.report.notebooks: error: {message}", file=sys.stderr)
            raise SystemExit(2)

    p = Parser(prog="python -m bbn.report.notebooks", description="Execute notebooks top to bottom.")
    p.add_argument("notebooks", nargs="+", metavar="NOTEBOOK", help="notebooks to execute, in order")
    p.add_argument("--quick", action="store_true", help="the quick preset (few runs and steps)")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="write data, figures and executed notebooks under DIR "
        "(default: the project's data/ and figures/, notebooks in place; build/quick with --quick)",
    )
    p.add_argument("--timeout", type=int, default=600, metavar="S", help="seconds a single cell may run (600)")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="notebooks executed at once (1)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    default_interrupt()
    p = _parser()
    try:
        args = p.parse_args(argv)
        if args.timeout < 1:
            raise ValueError(f"`--timeout` must be a positive integer; got {args.timeout}")
        if args.jobs < 1:
            raise ValueError(f"`--jobs` must be a positive integer; got {args.jobs}")
        for nb in args.notebooks:  # every input and output is checked before the first notebook runs
            read_notebook(nb)
        check_outputs(args.notebooks, args.quick, args.out)
    except ValueError as exc:
        print(f"bbn.report.notebooks: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bbn.report.notebooks: interrupted (no partial file was written)", file=sys.stderr)
        return 130
    t_all = time.perf_counter()
    try:
        if args.jobs == 1:
            for nb in args.notebooks:
                rc = _execute_one(nb, args)
                if rc:
                    return rc
        else:  # independent notebooks (they only read the data), each in its own kernel
            with ThreadPoolExecutor(max_workers=args.jobs) as pool:
                codes = list(pool.map(lambda nb: _execute_one(nb, args), args.notebooks))
            if any(codes):
                return 130 if 130 in codes else max(codes)
    except KeyboardInterrupt:
        print("bbn.report.notebooks: interrupted (a notebook written in place is left as it was)", file=sys.stderr)
        return 130
    n = len(args.notebooks)
    print(f"total: {time.perf_counter() - t_all:.1f} s for {n} notebook{'s' if n > 1 else ''}", flush=True)
    return 0


def _execute_one(nb: str, args: argparse.Namespace) -> int:
    """`execute` one notebook of the command line; its exit status (errors: one line on stderr)."""
    t0 = time.perf_counter()
    try:
        execute(nb, quick=args.quick, out=args.out, timeout=args.timeout)
    except NotebookError as exc:
        print(f"bbn.report.notebooks: error: {exc}", file=sys.stderr)
        return 1
    except (ValueError, OSError) as exc:  # e.g. the executed notebook cannot be written (full disk)
        print(f"bbn.report.notebooks: error: {nb}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"bbn.report.notebooks: interrupted in {nb} (it was not rewritten; a rerun starts it again)",
            file=sys.stderr,
        )
        return 130
    print(f"{nb}: {time.perf_counter() - t0:6.1f} s", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
