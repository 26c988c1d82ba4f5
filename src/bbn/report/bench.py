"""Benchmark: agent-steps per second of every agent, and the wall time of the experiments.

``python -m bbn.report.bench [--steps N] [--repeat K] [--agents NAME ...] [--no-experiments]``
``python -m bbn.report.bench --figures`` (``make bench-figures``): ``make figures`` from an empty data
folder in a scratch copy of the repository, timed step by step.
``python -m bbn.report.bench --test`` (``make bench-test``): ``make test`` on a fresh clone of the
committed code, its pytest time and slowest tests.

Every target is printed as met or missed, with what was measured and, for the run-loop rows, the
profile: the functions that took the largest shares of the time (cProfile, own time) and the
Python function calls per step (the interpreter's share of a step of 20 runs).

An *agent-step* is one run advancing one time step: the world step, the agent's
update (counts, internal reward, planning) and its action choice.  The agent rows
run the one run loop with ``measure=False`` (no error measurements); the experiment
rows run the three full experiments as ``make figures`` does (all agents, 20 runs,
3000 steps, with every measurement), without the cache.  BLAS is limited to one
thread so the numbers are one-core numbers.  Each figure is the best of `--repeat`
runs (the least disturbed by other load on a shared machine).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import platform  # noqa: E402
import pstats  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import IO, Any, Callable, cast  # noqa: E402

import numpy as np  # noqa: E402

from .. import io  # noqa: E402
from ..agents import ALL_AGENTS, REGISTRY  # noqa: E402
from ..agents.planners import kernels  # noqa: E402
from ..agents.planning import PlanningAgent  # noqa: E402
from ..analysis.sweep_grid import GRIDS, Sweep  # noqa: E402
from ..analysis.sweeps import run_batch  # noqa: E402
from ..engine.config import EXPERIMENTS, ExperimentConfig  # noqa: E402
from ..engine.runner import RunSpec, run_experiment  # noqa: E402

__all__ = [
    "agent_steps_per_second",
    "experiment_wall_time",
    "profile_top",
    "replication_workload",
    "scratch_copy",
    "bench_figures",
    "bench_test",
    "main",
]


def agent_steps_per_second(name: str, n_runs: int, n_steps: int, repeat: int = 3) -> float:
    """Best-of-`repeat` agent-steps per second of agent `name` (stationary world, no measurements)."""
    return _timed(name, n_runs, n_steps, repeat)[0]


def _timed(name: str, n_runs: int, n_steps: int, repeat: int) -> tuple[float, float]:
    """(agent-steps per second, share of the run spent planning) of the best of `repeat` runs."""
    best, share = np.inf, 0.0
    plan = PlanningAgent._plan
    for _ in range(repeat):
        spent = [0.0]

        def timed_plan(self, spent=spent):
            t = time.perf_counter()
            plan(self)
            spent[0] += time.perf_counter() - t

        PlanningAgent._plan = timed_plan  # type: ignore[method-assign]  # timed, restored below
        try:
            t0 = time.perf_counter()
            run_experiment(
                [(name, None)], RunSpec(n_runs=n_runs, n_steps=n_steps, seed=0, progress=False, measure=False)
            )
            wall = time.perf_counter() - t0
        finally:
            PlanningAgent._plan = plan  # type: ignore[method-assign]  # restored
        if wall < best:
            best, share = wall, spent[0] / wall
    return n_runs * n_steps / best, share


def compile_times(python: str = sys.executable) -> tuple[float, float]:
    """(seconds to compile the planners' kernels into an empty cache, seconds to load them from it),
    each in a fresh process (`bbn.agents.planners.kernels`)."""
    code = "import bbn.agents.planners as p; p.kernels(); print(p.compile_seconds())"
    out = []
    with tempfile.TemporaryDirectory(prefix="bbn-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for _ in range(2):
            proc = subprocess.run([python, "-c", code], capture_output=True, text=True, env=env, check=True)
            out.append(float(proc.stdout.strip().splitlines()[-1]))
    return out[0], out[1]


def experiment_wall_time(name: str, repeat: int = 1) -> float:
    """Best-of-`repeat` wall time of experiment `name` with its default config (no cache)."""
    cfg = ExperimentConfig(cast(Any, name))  # a str; ExperimentConfig checks it names a setting
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        run_experiment(
            cfg.agent_configs(),
            RunSpec(
                n_runs=cfg.n_runs,
                n_steps=cfg.n_steps,
                seed=cfg.seed,
                schedule=cfg.schedule(),
                eval_every=cfg.eval_every,
                progress=False,
            ),
        )
        best = min(best, time.perf_counter() - t0)
    return best


#: Targets: agent-steps/s of every agent with 20 runs (BBN's own target: `AGENT_TARGETS`); one
#: 35-cell sweep (20 runs x 3000 steps per cell) and ``make figures`` from an empty data folder, in
#: seconds on the 2-core reference machine.
AGENT_TARGET = 200_000
#: The runs of a batch of the agent rows (the experiments' 20 runs).
BATCH = 20
AGENT_TARGETS = {"bbn": 400_000}
SWEEP_TARGET_S = 10.0
FIGURES_TARGET_S = 180.0


def sweep_wall_time(agent: str = "bbn", experiment: str = "stationary") -> tuple[int, float]:
    """(cells, wall seconds) of the default 7 x 5 sweep of `agent` in `experiment`, computed
    from scratch in one process (no cache), as one batch of every cell (`bbn.analysis.sweeps.run_batch`,
    what `run_sweeps` with one job does)."""
    sweep = Sweep(experiment, agent, GRIDS[agent])
    idxs = [idx for idx, _ in sweep.cells()]
    t0 = time.perf_counter()
    run_batch(sweep, idxs)
    return len(idxs), time.perf_counter() - t0


def profile_top(fn: Callable[[], object], k: int = 3) -> tuple[list[tuple[str, float]], int]:
    """([(function, share of the time)] of the `k` functions with the most own time while `fn`
    runs under cProfile, the number of Python-level function calls)."""
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    st = pstats.Stats(prof)
    rows = cast(dict[tuple[str, int, str], tuple[int, int, float, float, Any]], st.stats)  # type: ignore[attr-defined]
    total = sum(r[2] for r in rows.values()) or 1.0
    top = sorted(rows.items(), key=lambda kv: -kv[1][2])[:k]
    out = []
    for (file, _, func), r in top:
        mod = Path(file).stem if file.startswith(("/", ".")) or file.endswith(".py") else ""
        name = func.strip("<>").replace("method '", "").replace("' of 'numpy.ufunc' objects", " (numpy)")
        out.append((f"{mod}.{name}" if mod else name, r[2] / total))
    calls = sum(r[1] for r in rows.values())
    return out, calls


def _profile_line(fn: Callable[[], object], steps: int) -> str:
    top, calls = profile_top(fn)
    shares = ", ".join(f"{name} {share:.0%}" for name, share in top)
    return f"profile: {shares}; {calls / steps:,.0f} Python calls per step"


#: The replication's code on this machine (one 3000-step run, depending on the agent), restated in
#: paper/sources.md: the yardstick of the 20x target.
REPLICATION_STEPS_PER_S = (2_600, 6_100)
REPLICATION_TARGET = 20
#: The re23-profile workload: the replication's first world, its conventions, 20 runs x 3000 steps.
REPLICATION_AGENTS = ("zeta-rmax", "zeta-eb", "rmax", "beb", "epsilon-greedy")


def replication_workload(agent: str, python: str = sys.executable) -> float:
    """Whole-process seconds of ``python -m bbn run stationary`` for `agent` on the replication's
    world ``Stationary_-1_1`` under its conventions (``--conventions re23``), 20 runs x 3000 steps,
    every measurement, no cache (a scratch output folder)."""
    world = io.paths().root / "data" / "external" / "re23" / "Stationary_-1_1.npz"
    with tempfile.TemporaryDirectory(prefix="bbn-bench-re23-") as out:
        cmd = [python, "-m", "bbn", "run", "stationary", "--world", str(world), "--conventions", "re23"]
        cmd += ["--agents", agent, "--runs", "20", "--steps", "3000", "--out", out, "--force", "--quiet"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - t0


def startup_seconds(python: str = sys.executable) -> float:
    """Whole-process seconds of a 1-run, 1-step ``python -m bbn run`` (the start-up of a run:
    imports and the compiled kernels read from their cache)."""
    with tempfile.TemporaryDirectory(prefix="bbn-bench-start-") as out:
        cmd = [python, "-m", "bbn", "run", "stationary", "--agents", "zeta-rmax", "--runs", "1", "--steps", "10"]
        t0 = time.perf_counter()
        subprocess.run([*cmd, "--out", out, "--force", "--quiet"], check=True, capture_output=True)
        return time.perf_counter() - t0


#: `make test` on a fresh clone, seconds of pytest.
TEST_TARGET_S = 90.0


def bench_test() -> int:
    """``make test`` on a fresh clone of the committed code: ``make venv`` first (its environment,
    timed apart), then ``make test``; prints pytest's time against the target and the slowest tests."""
    root = io.paths().root
    with tempfile.TemporaryDirectory(prefix="bbn-bench-test-") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(root), str(clone)], check=True)
        print(f"# make test on a fresh clone ({clone}, commit {_head(root)}); {_machine()}", flush=True)
        t0 = time.perf_counter()
        subprocess.run(["make", "--no-print-directory", "-C", str(clone), "venv"], check=True, capture_output=True)
        setup = time.perf_counter() - t0
        env = {**os.environ, "PYTEST_ADDOPTS": "--durations=8"}
        t0 = time.perf_counter()
        cmd = ["make", "--no-print-directory", "-C", str(clone), "test"]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
    out = proc.stdout
    m = re.search(r"^=*\s*(\d+ (?:passed|failed).*?) in ([\d.]+)s", out, flags=re.M)  # pytest's summary line
    if proc.returncode != 0 or m is None:
        print(out[-3000:], proc.stderr[-2000:], sep="\n")
        why = f"failed with status {proc.returncode}" if proc.returncode else "printed no pytest summary line"
        print(f"bbn.report.bench: error: make test {why}", file=sys.stderr)
        return 1
    seconds = float(m.group(2))
    print("# slowest tests (seconds, pytest --durations):")
    for line in re.findall(r"^[\d.]+s (?:setup|call|teardown) +\S+$", out, flags=re.M):
        print(f"#   {line}")
    print(f"{'make venv (fresh clone)':<24}{setup:>9.1f}s")
    print(
        f"{'make test (pytest)':<24}{seconds:>9.1f}s   target <= {TEST_TARGET_S:.0f} s: "
        f"{_met(seconds <= TEST_TARGET_S)}: {m.group(1)}; {wall:.0f} s with make's checks"
    )
    return 0


def _own_code(repo: Path) -> dict[str, str]:
    """The environment of a command run in the copy `repo` with this interpreter: the copy's own
    ``src`` first on the path (an editable install would import the working tree's code)."""
    return {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(repo / "src"), os.environ.get("PYTHONPATH")])),
    }


def _head(root: Path) -> str:
    proc = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return proc.stdout.strip() or "unknown"


def _met(ok: bool) -> str:
    return "met" if ok else "missed"


def scratch_copy(dest: Path) -> Path:
    """Copy the repository's tracked files into `dest`, without the generated data (data/external stays)."""
    root = io.paths().root
    listed = subprocess.run(["git", "-C", str(root), "ls-files", "-z"], capture_output=True, check=True).stdout
    for rel in filter(None, listed.decode().split("\0")):
        if rel.startswith("data/") and not rel.startswith("data/external/"):
            continue
        src, dst = root / rel, dest / rel
        if src.is_file():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    (dest / "data").mkdir(exist_ok=True)
    return dest


def bench_figures(python: str = sys.executable, jobs: int = 2) -> int:
    """``make figures`` from an empty data folder in a scratch copy; prints each step's time and the total."""
    with tempfile.TemporaryDirectory(prefix="bbn-bench-figures-") as tmp:
        repo = scratch_copy(Path(tmp) / "repo")
        print(f"# make figures from an empty data/ in a scratch copy ({repo}); {_machine()}", flush=True)
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            ["make", "--no-print-directory", "-C", str(repo), "figures", "NO_VENV=1", f"PY={python}", f"JOBS={jobs}"],
            stdout=subprocess.PIPE,
            text=True,
            env=_own_code(repo),
        )
        lines = []
        for line in cast(IO[str], proc.stdout):  # (PIPE) shown as it comes (the data steps' bars go to stderr as usual)
            print(f"  | {line}", end="", flush=True)
            lines.append(line)
        proc.wait()
        total = time.perf_counter() - t0
    out = "".join(lines)
    if proc.returncode != 0:
        print(f"bbn.report.bench: error: make figures failed with status {proc.returncode}", file=sys.stderr)
        return 1
    print(f"{'phase':<36}{'seconds':>9}")
    for m in re.finditer(r"^\[([\w-]+)\]\s+([\d.]+) s", out, flags=re.M):
        print(f"{'data: ' + m.group(1):<36}{float(m.group(2)):>9.1f}")
    for m in re.finditer(r"^(notebooks/\S+):\s+([\d.]+) s", out, flags=re.M):
        print(f"{m.group(1):<36}{float(m.group(2)):>9.1f}")
    for m in re.finditer(r"^(data|total): ([\d.]+) s", out, flags=re.M):
        print(
            f"{m.group(1) + (' (all data steps)' if m.group(1) == 'data' else ' (notebooks, ' + str(jobs) + ' at once)'):<36}"  # noqa: E501
            f"{float(m.group(2)):>9.1f}"
        )
    verdict = "met" if total <= FIGURES_TARGET_S else "missed"
    print(f"{'make figures (wall)':<36}{total:>9.1f}   target <= {FIGURES_TARGET_S:.0f} s: {verdict}")
    return 0


def _machine() -> str:
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bbn.report.bench", description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000, help="steps per run for the agent rows (default 3000)")
    p.add_argument("--repeat", type=int, default=3, help="take the best of this many runs (default 3)")
    p.add_argument("--agents", nargs="+", default=list(ALL_AGENTS), help="agents to time (default: all)")
    p.add_argument("--no-experiments", action="store_true", help="skip the three full experiments")
    p.add_argument("--no-sweep", action="store_true", help="skip the 35-cell sweep")
    p.add_argument("--no-replication", action="store_true", help="skip the five re23-profile runs")
    p.add_argument("--no-profile", action="store_true", help="no profile lines")
    p.add_argument("--figures", action="store_true", help="time `make figures` from an empty data/ instead")
    p.add_argument("--test", action="store_true", help="time `make test` on a fresh clone instead")
    args = p.parse_args(argv)
    if args.figures:
        return bench_figures()
    if args.test:
        return bench_test()
    for a in args.agents:
        if a not in REGISTRY:
            print(f"bbn.report.bench: error: `--agents`: unknown agent {a!r}")
            return 2
    print(
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')}"
    )
    print(
        f"# agent-steps per second (best of {args.repeat}; {args.steps} steps; world step + update + "
        "planning + action choice)"
    )
    cold, warm = compile_times()
    print(
        f"# compiled planners: {cold:.1f} s to compile into an empty cache, {warm:.1f} s to load from it "
        "(once per process)"
    )
    kernels()  # loaded here, not inside the first timed run
    print(f"{'agent':<16}{'20 runs':>12}{'1 run':>12}   target (20 runs)")
    for a in args.agents:
        many, share = _timed(a, 20, args.steps, args.repeat)
        one = agent_steps_per_second(a, 1, args.steps, args.repeat)
        target = AGENT_TARGETS.get(a, AGENT_TARGET)
        why = f"{many:,.0f} {'>=' if many >= target else '<'} {target:,}"
        if share:
            why += f"; planning {share:.0%} of the time, {1e6 * share * 20 / many:.0f} us of each step of 20 runs"
        print(f"{a:<16}{many:>12,.0f}{one:>12,.0f}   {_met(many >= target)}: {why}", flush=True)
        if not args.no_profile:
            spec = RunSpec(n_runs=BATCH, n_steps=1000, seed=0, progress=False, measure=False)
            print(f"#   {_profile_line(lambda: run_experiment([(a, None)], spec), 1000)}", flush=True)
    if not args.no_sweep:
        n, wall = sweep_wall_time()
        print(f"# one sweep: bbn, C x gamma, stationary, {n} cells of 20 runs x 3000 steps, one process, no cache")
        print(
            f"{'sweep':<16}{wall:>11.1f}s   target <= {SWEEP_TARGET_S:.0f} s: {_met(wall <= SWEEP_TARGET_S)}: "
            f"{n * 20 * 3000 / wall:,.0f} agent-steps/s",
            flush=True,
        )
        if not args.no_profile:
            sweep = Sweep("stationary", "bbn", GRIDS["bbn"])
            idxs = [idx for idx, _ in sweep.cells()][:7]
            print(f"#   7 of the cells, {_profile_line(lambda: run_batch(sweep, idxs), 3000)}", flush=True)
    if not args.no_experiments:
        print("# full experiments: all agents, 20 runs x 3000 steps, with measurements (best of 1)")
        total = 0.0
        for e in EXPERIMENTS:
            wall = experiment_wall_time(e)
            total += wall
            print(f"{e:<16}{wall:>11.1f}s", flush=True)
        print(f"{'total':<16}{total:>11.1f}s")
    if not args.no_replication:
        lo, hi = (REPLICATION_TARGET * v for v in REPLICATION_STEPS_PER_S)
        start = startup_seconds()
        print(
            "# the re23 workload: world Stationary_-1_1, --conventions re23, 20 runs x 3000 steps, every "
            f"measurement, the whole process ({start:.1f} s of it is the start-up of a 10-step run)"
        )
        print(
            f"# target: {REPLICATION_TARGET}x the replication's code, which ran {REPLICATION_STEPS_PER_S[0]:,} to "
            f"{REPLICATION_STEPS_PER_S[1]:,} agent-steps/s on this machine: {lo:,} to {hi:,} agent-steps/s"
        )
        for a in REPLICATION_AGENTS:
            wall = replication_workload(a)
            rate = 20 * 3000 / wall
            verdict = "met" if rate >= hi else "missed" if rate < lo else "met for the slower of its agents"
            print(f"{a:<16}{wall:>11.1f}s {rate:>10,.0f} agent-steps/s   {verdict}", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
