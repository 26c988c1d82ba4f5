"""The README speaks to a stranger: the files its tables name exist, and no internal wording."""

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()

_FILE = re.compile(r"^[\w.-]+(/[\w.-]*)*$")
_EXT = (".txt", ".py", ".md", ".ipynb", ".toml", ".npz", ".json", ".cff", ".png", ".pdf", ".sh")


def _named_files(row: str) -> list[str]:
    """Paths a table row names: backticked tokens that look like a file or folder, and link targets."""
    names = []
    for token in re.findall(r"`([^`]+)`", row):
        token = token.strip()
        if not _FILE.match(token) or token.startswith((".venv", "build/")):  # generated, not in the repository
            continue
        if "/" in token or token.endswith(_EXT):
            names.append(token)
    names += [t for t in re.findall(r"\]\(([^)#]+)\)", row) if "://" not in t]
    return names


def test_every_file_a_readme_table_names_exists():
    rows = [line for line in README.splitlines() if line.startswith("|") and not set(line) <= set("|-: ")]
    assert len(rows) > 20  # the claims, commands and benchmark tables
    named = [(row, name) for row in rows for name in _named_files(row)]
    assert any(name == "paper/claims.md" for _, name in named)  # the check sees the results table
    missing = [name for _, name in named if not (REPO / name).exists()]
    assert not missing, f"README tables name files that do not exist: {missing}"


def test_every_relative_link_of_the_readme_exists():
    links = [t for t in re.findall(r"\]\(([^)#\s]+)\)", README) if "://" not in t]
    links += re.findall(r'<img src="([^"]+)"', README)
    assert links
    assert [t for t in links if not (REPO / t).exists()] == []


def test_no_internal_wording():
    for word in (r"\bissue", r"REFERENCE\.md", r"\bthe lead\b", r"\bsession\b", "reference machine"):
        assert not re.search(word, README, flags=re.IGNORECASE), word
    # the report's short name of the replication is defined ("Re23") before any other use (paths
    # and the `--conventions re23` flag, in lower case, name files and values, not the work)
    first = re.search(r"\bRe23\b", README)
    assert first is None or README[first.start() - 1] == '"', README[first.start() - 80 : first.end()]


def test_the_crossval_tables_are_those_of_the_generated_report():
    generated = (REPO / "paper" / "crossval.md").read_text()
    rows = [
        line
        for line in generated.splitlines()
        if line.startswith("| ") and "agrees" in line or line.startswith("| ") and "differs" in line
    ]
    head = generated.index("## Under the default conventions")
    tail = generated.find("\n## ", head + 5)
    wanted = [r for r in rows if generated.index(r) < (tail if tail > 0 else len(generated))]
    assert wanted
    report = (REPO / "paper" / "reproduction.md").read_text()
    for row in wanted:  # the re23 and default tables, row for row
        assert row in report, row


def test_the_verdict_table_is_the_one_the_data_give():
    """Every verdict the README quotes, its seed stability and its seed-fragile mark, are generated
    from the committed data (`bbn.report.readme.verdict_table`)."""
    from bbn.report.readme import verdict_table

    table = verdict_table(REPO / "data")
    assert table in README, "the README's verdict table differs: paste `python -m bbn.report.readme`"
    assert "seed-fragile" in README


def test_the_first_screen_names_the_commands_and_the_verdicts():
    first = "\n".join(README.splitlines()[:60])
    for text in (
        "make clean-data && make figures",
        "make verify",
        "make test",
        "Reproduces",
        "redraws",
        "## The verdicts",
    ):
        assert text in first, text
    assert len(README.splitlines()) <= 160


def test_the_machine_of_the_timings_is_named():
    assert "Intel(R) Xeon(R) Processor" in README and "Debian GNU/Linux 12" in README and "Python 3.11.7" in README


def test_the_report_quotes_the_same_verdict_tables():
    """paper/reproduction.md quotes the README's generated verdict tables, row for row."""
    from bbn.report.readme import verdict_table

    report = (REPO / "paper" / "reproduction.md").read_text()
    assert verdict_table(REPO / "data") in report, "paste `python -m bbn.report.readme` into paper/reproduction.md"
    assert report.startswith("# [~Re] ")  # the status in the title: some claims hold, some do not
