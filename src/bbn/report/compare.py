"""One stated rule for comparing two results, array by array, and the verdicts it gives.

Every array of every result file falls in one of three kinds (`RULES`, plain data: the first
row whose file pattern and array pattern match decides):

- *platform-independent* (`EXACT`): compared bit for bit.  Integer and string arrays (agents,
  run indices, steps, grid values), rewards and whatever is made only of them and of counts by
  + - * / (cumulative rewards, their means, window sums, steps to recover).  IEEE 754 rounds
  these operations exactly, and the summation order is fixed by the code, so every machine
  gets the same bits once the trajectories are the same.
- *within tolerance* (`TOLERANT`): derived from linear solves (LAPACK and BLAS, whose kernels
  OpenBLAS picks by CPU) or from transcendental functions (numpy's ``exp`` and ``log`` are
  dispatched by CPU too, and the C library's differ between systems): the policy value error,
  the internal reward (entropies, logarithms, zeta), the world's transition probabilities
  (Dirichlet draws: gamma variates computed with ``log`` and ``exp``) and hence the L1
  transition error and its metrics.  Compared element by element with ``|a - b| <= ATOL +
  RTOL * max(|a|, |b|)``.  On x86-64 machines with the same C library the probabilities, and
  so the L1 errors, come out bit-identical (the verdict then says *identical*); the tolerance
  is what keeps the rule true on another libm (arm64, macOS).
- *platform-dependent* (`REPORTED`): timings (wall times, ``cell_wall_time_s``, the scaling
  study): never compared, only named in the verdict.

The verdict of an array (`compare_arrays`) is *identical*, *within tolerance* (with the largest
absolute and relative difference), or *differs* (how many elements, the first one's index,
the largest difference); `compare_npz` gives one per array of two ``.npz`` files, and
`compare_text` compares two generated tables as text, with their hash columns masked.
"""

from __future__ import annotations

import difflib
import fnmatch
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = [
    "EXACT",
    "TOLERANT",
    "REPORTED",
    "RTOL",
    "ATOL",
    "Rule",
    "RULES",
    "rule_for",
    "Verdict",
    "compare_arrays",
    "compare_npz",
    "compare_text",
    "mask_hashes",
    "file_verdict",
]

EXACT, TOLERANT, REPORTED = "platform-independent", "within tolerance", "platform-dependent"

#: Tolerance of a `TOLERANT` array: ``|a - b| <= ATOL + RTOL * max(|a|, |b|)`` element by element.
#:
#: Why these values.  The values are at most ``1 / (1 - gamma) = 80`` in size (gamma <= 0.9875 in
#: the sweeps), and a policy evaluation is a 25 x 25 solve of condition number at most
#: ``(1 + gamma) / (1 - gamma) < 160`` (infinity norm): another correct BLAS kernel moves a value
#: by roughly ``160 * 25 * 2.2e-16 * 80 ~ 7e-11`` at the very worst, and by much less in practice.
#: Measured on one machine with OpenBLAS forced to another kernel (``OPENBLAS_CORETYPE=Haswell``
#: instead of SkylakeX), the policy value errors of the BBN runs (whose trajectories stayed the
#: same) differed by at most 6e-13 (1.3e-12 relative) where only the rounding differed; the
#: larger differences there (6e-11 and up) came with a greedy action chosen otherwise between
#: two nearly tied ones, a decision, not a rounding.  Hence an absolute floor of 1e-10 (over 100
#: times the rounding seen, and above the worst case of larger values) plus a relative 1e-9.
RTOL = 1e-9
ATOL = 1e-10


@dataclass(frozen=True)
class Rule:
    """How an array is compared: its `kind` (`EXACT`, `TOLERANT` or `REPORTED`) and why."""

    kind: str
    why: str
    explicit: bool = True
    """False for the fallback of an array no row of `RULES` names (compared exactly)."""

    @property
    def label(self) -> str:
        """``exact``, ``rtol=1e-09, atol=1e-10`` or ``not compared``."""
        return {EXACT: "exact", TOLERANT: f"rtol={RTOL:g}, atol={ATOL:g}", REPORTED: "not compared"}[self.kind]

    def __post_init__(self) -> None:
        if self.kind not in (EXACT, TOLERANT, REPORTED):
            raise ValueError(f"`kind` must be one of {EXACT!r}, {TOLERANT!r}, {REPORTED!r}; got {self.kind!r}")


_DESIGN = Rule(EXACT, "what was run: agent names, run indices, measured steps, change steps, grid values")
_REWARD = Rule(EXACT, "rewards of the visited states (the world's values) and their sums, window sums and means")
_COUNT = Rule(EXACT, "a number of steps")
_WORLD = Rule(EXACT, "the world's rewards, cells, start and horizon: integers and copied values")
_WORLD_P = Rule(
    TOLERANT, "transition probabilities drawn from Dirichlet laws (gamma variates: log and exp of the C library)"
)
_L1 = Rule(
    TOLERANT,
    "L1 distance between counts / visits and the true probabilities, which are drawn with "
    "log and exp (bit-identical with the same C library)",
)
_CHANGE = Rule(
    TOLERANT, "L1 distance between the true transition probabilities before and after a change (drawn with log and exp)"
)
_INTERNAL = Rule(TOLERANT, "internal reward: entropies, logarithms and zeta (transcendental functions)")
_SOLVE = Rule(TOLERANT, "V*(s0) - V^pi(s0) from linear solves (LAPACK and BLAS kernels chosen by CPU)")
_TIMING = Rule(REPORTED, "a wall time: depends on the machine and its load")
_STATISTIC = Rule(
    TOLERANT,
    "a difference of per-run means, its standard error, interval, margin or Holm-adjusted p-value of the "
    "stability study (of rewards, exact, and of L1 errors, within tolerance)",
)
_DECIDED = Rule(EXACT, "what the stability study decided: the parts' names, studies, indices and verdicts")
_SCALING = Rule(
    REPORTED,
    "the scaling study is a timing: its times, their fits and the diagnostics measured "
    "with them are reported, not compared",
)
_SCALING_DESIGN = Rule(
    EXACT, "the scaling study's design: sizes, batch sizes, steps per timing, bytes of the agents' arrays"
)

#: ``(file pattern, array patterns, rule)``: the first row whose file pattern matches the file's
#: path under its data folder (POSIX, `fnmatch`) and one of whose array patterns matches the
#: array's name decides.  Every array of the committed results is named by a row
#: (``tests/test_verify.py`` checks it); another array falls back to an exact comparison.
RULES: tuple[tuple[str, tuple[str, ...], Rule], ...] = (
    ("scaling.npz", ("series", "fit_keys", "runs", "sides", "n_states", "steps", "agent_bytes"), _SCALING_DESIGN),
    ("scaling.npz", ("*",), _SCALING),
    ("*", ("cell_wall_time_s", "*wall_time*"), _TIMING),
    ("*.world.npz", ("P",), _WORLD_P),
    ("*.world.npz", ("*",), _WORLD),
    ("stability/worlds/drawn/*.npz", ("P",), _WORLD_P),
    ("stability/worlds/drawn/*.npz", ("*",), _WORLD),
    ("stability/verdicts.npz", ("diff", "se", "ci_low", "ci_high", "p_holm", "margin"), _STATISTIC),
    ("stability/verdicts.npz", ("*",), _DECIDED),
    ("*", ("reward_ext", "cum_reward_*", "metric__cum_reward_*", "metric__reward_after_change"), _REWARD),
    ("*", ("metric__recovery_time", "metric__recovery_time_common"), _COUNT),
    ("*", ("transition_error_l1", "l1_*", "metric__l1_*", "rule__recovery_threshold"), _L1),
    ("*", ("change_l1_all", "change_l1_changed"), _CHANGE),
    ("*", ("reward_int",), _INTERNAL),
    ("*", ("policy_value_error", "policy_value_error_*"), _SOLVE),
    ("*", ("agents", "runs", "eval_steps", "change_steps", "param_names", "values_*"), _DESIGN),
)

_FALLBACK = Rule(EXACT, "no row of RULES names this array: compared exactly", explicit=False)


def rule_for(path: str, name: str) -> Rule:
    """The rule of array `name` in the result file at `path` (POSIX, relative to its data folder).

    >>> rule_for("sweeps/bbn_C-x-gamma_stationary.npz", "cell_wall_time_s").kind
    'platform-dependent'
    >>> rule_for("stationary.npz", "policy_value_error").kind, rule_for("stationary.npz", "reward_ext").kind
    ('within tolerance', 'platform-independent')
    """
    for file_pattern, names, rule in RULES:
        if fnmatch.fnmatchcase(path, file_pattern) and any(fnmatch.fnmatchcase(name, p) for p in names):
            return rule
    return _FALLBACK


@dataclass(frozen=True)
class Verdict:
    """The comparison of one array (or table): `status` is ``identical``, ``within tolerance``,
    ``differs``, ``not compared`` (platform-dependent), ``missing`` (committed only) or ``extra``
    (regenerated only)."""

    name: str
    status: str
    rule: Rule | None = None
    detail: str = ""
    n_differ: int = 0
    size: int = 0
    first: tuple[int, ...] | None = None
    max_abs: float = 0.0
    max_rel: float = 0.0

    @property
    def agrees(self) -> bool:
        return self.status in ("identical", "within tolerance", "not compared")

    def text(self) -> str:
        """One phrase: ``identical``, ``within tolerance (max rel diff 3e-13, max abs diff 1e-14)``, ..."""
        if self.status == "within tolerance":
            return f"within tolerance (max rel diff {self.max_rel:.2g}, max abs diff {self.max_abs:.2g})"
        if self.status == "differs":
            return f"DIFFERS: {self.name} ({self.detail})"
        if self.status == "not compared" and self.rule is not None:
            return f"not compared ({self.rule.kind})"
        return self.status


def _index(flat: int, shape: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(int(i) for i in np.unravel_index(flat, shape)) if shape else ()


def _differences(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> tuple[float, float]:
    """Largest absolute and relative (to ``max(|a|, |b|)``) difference over the elements `where`."""
    if not where.any():
        return 0.0, 0.0
    x, y = a[where].astype(float), b[where].astype(float)
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.abs(x - y)
        d = np.where(np.isnan(d), np.inf, d)  # NaN against a number, or inf against -inf
        scale = np.maximum(np.abs(x), np.abs(y))
        rel = np.where(scale > 0, d / np.where(scale > 0, scale, 1.0), 0.0)
    rel = np.where(np.isnan(rel), np.inf, rel)
    return float(d.max()), float(rel.max())


def compare_arrays(name: str, a: np.ndarray, b: np.ndarray, rule: Rule) -> Verdict:
    """The verdict of the committed array `a` against the regenerated `b` under `rule`."""
    a, b = np.asarray(a), np.asarray(b)
    if rule.kind == REPORTED:
        return Verdict(name, "not compared", rule, size=a.size)
    if a.shape != b.shape:
        return Verdict(name, "differs", rule, f"shape {a.shape} against {b.shape}", size=a.size)
    numeric = a.dtype.kind in "biufc" and b.dtype.kind in "biufc"
    if not numeric and a.dtype.kind != b.dtype.kind:
        return Verdict(name, "differs", rule, f"dtype {a.dtype} against {b.dtype}", size=a.size)
    same = a == b
    if numeric and a.dtype.kind in "fc" and b.dtype.kind in "fc":
        same = same | (np.isnan(a) & np.isnan(b))
    if same.all():
        return Verdict(name, "identical", rule, size=a.size)
    off = ~same
    if rule.kind == TOLERANT and numeric:
        with np.errstate(invalid="ignore", over="ignore"):
            x, y = a.astype(float), b.astype(float)
            off = off & ~(np.abs(x - y) <= ATOL + RTOL * np.maximum(np.abs(x), np.abs(y)))
        if not off.any():
            max_abs, max_rel = _differences(a, b, ~same)
            return Verdict(
                name,
                "within tolerance",
                rule,
                n_differ=int((~same).sum()),
                size=a.size,
                max_abs=max_abs,
                max_rel=max_rel,
            )
    n = int(off.sum())
    first = _index(int(np.flatnonzero(off)[0]), a.shape)
    where = f"first at {list(first)}" if first else "a scalar"
    if numeric:
        max_abs, max_rel = _differences(a, b, off)
        how = f"max abs diff {max_abs:.3g}, max rel diff {max_rel:.3g}"
        if rule.kind == TOLERANT:
            how += f", beyond rtol={RTOL:g}, atol={ATOL:g}"
    else:
        max_abs = max_rel = float("nan")
        i = int(np.flatnonzero(off)[0])
        how = f"{a.flat[i].item()!r} against {b.flat[i].item()!r}"
    return Verdict(
        name,
        "differs",
        rule,
        f"{n:,} of {a.size:,} elements, {where}; {how}",
        n_differ=n,
        size=a.size,
        first=first,
        max_abs=max_abs,
        max_rel=max_rel,
    )


def compare_npz(committed: str | Path, regenerated: str | Path, rel: str | None = None) -> list[Verdict]:
    """One `Verdict` per array of two ``.npz`` files, in name order (arrays of one file only:
    ``missing`` or ``extra``).  `rel`: the file's path under its data folder, which `rule_for`
    matches (default: its name)."""
    rel = Path(committed).name if rel is None else rel
    out = []
    with np.load(committed, allow_pickle=False) as old, np.load(regenerated, allow_pickle=False) as new:
        for name in sorted(set(old.files) | set(new.files)):
            rule = rule_for(rel, name)
            if name not in new.files:
                out.append(Verdict(name, "missing", rule, "not in the regenerated file"))
            elif name not in old.files:
                out.append(Verdict(name, "extra", rule, "not in the committed file"))
            else:
                out.append(compare_arrays(name, old[name], new[name], rule))
    return out


def file_verdict(verdicts: Sequence[Verdict]) -> tuple[str, str]:
    """``(status, phrase)`` of a whole file from its arrays' verdicts: ``differs`` when one array
    differs or is missing or extra, else ``within tolerance`` when one is, else ``identical``;
    the phrase names the arrays not compared."""
    bad = [v for v in verdicts if not v.agrees]
    skipped = [v.name for v in verdicts if v.status == "not compared"]
    note = f" (not compared, {REPORTED}: {', '.join(skipped)})" if skipped else ""
    if bad:
        parts = [
            v.text().removeprefix("DIFFERS: ") if v.status == "differs" else f"{v.status} array {v.name}" for v in bad
        ]
        return "differs", "DIFFERS: " + "; ".join(parts) + note
    tolerant = [v for v in verdicts if v.status == "within tolerance"]
    if tolerant:
        worst = max(tolerant, key=lambda v: v.max_rel)
        return "within tolerance", (
            f"within tolerance (max rel diff {worst.max_rel:.2g} in {worst.name}, max abs "
            f"diff {max(v.max_abs for v in tolerant):.2g})" + note
        )
    return "identical", "identical" + note


_SEPARATOR = re.compile(r"^\|(\s*:?-+:?\s*\|)+\s*$")


def mask_hashes(text: str) -> str:
    """`text` with every cell of a markdown-table column whose header names a hash replaced by
    ``<hash>``: the engine hash of a table changes with any edit of the engine's source, even of a
    comment, which is not what a reproduction check compares (the regeneration test checks it).

    >>> print(mask_hashes("| run | engine hash |\\n|---|---|\\n| 1 | e6705ab9b83f |"))
    | run | engine hash |
    |---|---|
    | 1 | <hash> |
    """
    lines = text.split("\n")
    hashed: list[int] = []
    for i, line in enumerate(lines):
        if _SEPARATOR.match(line) and i > 0 and lines[i - 1].startswith("|"):
            header = [c.strip().lower() for c in lines[i - 1].strip().strip("|").split("|")]
            hashed = [j for j, c in enumerate(header) if "hash" in c]
        elif not line.startswith("|"):
            hashed = []
        elif hashed and not _SEPARATOR.match(line):
            cells = line.strip().strip("|").split("|")
            for j in hashed:
                if j < len(cells):
                    cells[j] = " <hash> "
            lines[i] = "|" + "|".join(cells) + "|"
    return "\n".join(lines)


def compare_text(name: str, committed: str, regenerated: str) -> Verdict:
    """The verdict of two generated tables, compared line by line after `mask_hashes`: identical,
    or how many lines differ and the first of them."""
    a, b = mask_hashes(committed).splitlines(), mask_hashes(regenerated).splitlines()
    if a == b:
        return Verdict(name, "identical", size=len(a))
    ops = [op for op in difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes() if op[0] != "equal"]
    n = sum(max(i2 - i1, j2 - j1) for _, i1, i2, j1, j2 in ops)
    _, i1, i2, j1, j2 = ops[0]
    x, y = (a[i1] if i1 < i2 else ""), (b[j1] if j1 < j2 else "")
    k = next((i for i, (c, d) in enumerate(zip(x, y)) if c != d), min(len(x), len(y)))  # first differing column

    def clip(s: str, present: bool) -> str:  # the text around column k
        if not present:
            return "(no line)"
        start = max(0, k - 25)
        return repr(("..." if start else "") + s[start : k + 35] + ("..." if len(s) > k + 35 else ""))

    detail = f"{n} line(s) differ, first at line {i1 + 1}: {clip(x, i1 < i2)} against {clip(y, j1 < j2)}"
    return Verdict(name, "differs", detail=detail, n_differ=n, size=len(a), first=(i1,))
