"""The environment files agree with each other, and the package metadata says what it needs."""

import re
import tomllib
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def _pins(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#") or line.startswith("-e"):
            continue
        name, sep, version = line.partition("==")
        assert sep, f"{path.name}: {line!r} is not an exact pin"
        pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    return pins


def test_binder_installs_exactly_the_pinned_environment():
    assert _pins(REPO / "binder" / "requirements.txt") == _pins(REPO / "environment.txt")
    assert (REPO / "binder" / "runtime.txt").read_text().strip() == "python-3.11"  # the reference Python
    post = (REPO / "binder" / "postBuild").read_text()
    assert "pip install --no-deps" in post  # the package, without touching the pins


def test_environment_installs_the_package_editable():
    lines = [line.strip() for line in (REPO / "environment.txt").read_text().splitlines() if line.strip()]
    assert lines[-1] == "-e ."


def test_every_direct_dependency_has_a_lower_bound_and_a_pin():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["requires-python"] == ">=3.11"
    pins = _pins(REPO / "environment.txt")
    for dep in project["dependencies"]:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)>=([0-9.]+)", dep)
        assert m, f"{dep!r}: needs a lower bound (name>=version)"
        name = m.group(1).lower()
        assert name in pins, f"{name} is not pinned in environment.txt"
        pinned = tuple(int(x) for x in re.findall(r"\d+", pins[name])[:3])
        assert pinned >= tuple(int(x) for x in m.group(2).split(".")), f"{name}: pin below its lower bound"
    assert {"tqdm", "joblib", "scipy"} <= {re.split(r"[<>=]", d)[0] for d in project["dependencies"]}


def test_citation_prefers_the_paper():
    cff = yaml.safe_load((REPO / "CITATION.cff").read_text())
    paper = cff["preferred-citation"]
    assert paper["title"] == "Bellmanian Bandit Network" and paper["year"] == 2014
    assert [a["family-names"] for a in paper["authors"]] == ["Bureau", "Sebag"]
    assert "Autonomously Learning Robots" in paper["collection-title"]
    assert cff["repository-code"].startswith("https://")
