"""Start-up: `make venv` compiles bytecode, and the light commands load no heavy library.

Timings are not tested (the machine's load decides them); what the start-up loads is.
"""

from __future__ import annotations

import base64
import hashlib
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
UV_HOME = REPO / "build" / "uv"


# --- make venv compiles bytecode --------------------------------------------------------------------
def _wheel(folder: Path) -> Path:
    """A pure-Python wheel of one module, ``tinymod``, built by hand (no build backend, no network)."""
    files = {
        "tinymod.py": "VALUE = 1\n",
        "tinymod-0.1.dist-info/METADATA": "Metadata-Version: 2.1\nName: tinymod\nVersion: 0.1\n",
        "tinymod-0.1.dist-info/WHEEL": (
            "Wheel-Version: 1.0\nGenerator: hand\nRoot-Is-Purelib: true\nTag: py3-none-any\n"
        ),
    }

    def digest(text: str) -> str:
        return base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()

    record = "".join(f"{n},sha256={digest(t)},{len(t.encode())}\n" for n, t in files.items())
    files["tinymod-0.1.dist-info/RECORD"] = record + "tinymod-0.1.dist-info/RECORD,,\n"
    path = folder / "tinymod-0.1-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    return path


def _build(tmp_path: Path, installer: str) -> Path:
    """Build a venv with env/venv.sh from an environment file holding only the hand-made wheel;
    returns the site-packages folder."""
    (tmp_path / "env").mkdir()
    shutil.copy2(REPO / "env" / "venv.sh", tmp_path / "env" / "venv.sh")
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (tmp_path / "environment.txt").write_text(f"{_wheel(tmp_path)}\n")
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "projmod.py").write_text("VALUE = 2\n")  # the project's own package, as -e . installs it
    env = {
        **os.environ,
        "INSTALLER": installer,
        "PIP_NO_INDEX": "1",
        "UV_OFFLINE": "1",
        "UV_HOME": str(UV_HOME),
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    res = subprocess.run(
        ["bash", "env/venv.sh", "venv", sys.executable],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    if installer == "uv":
        assert "(uv " in res.stdout, res.stdout + res.stderr  # not the pip fallback
    site = subprocess.run(
        [str(tmp_path / "venv" / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    return Path(site)


def _compiled(site: Path, module: str) -> bool:
    tag = sys.implementation.cache_tag
    return (site / "__pycache__" / f"{module}.{tag}.pyc").is_file()


@pytest.mark.skipif(not (UV_HOME / "bin" / "uv").is_file(), reason="uv is not bootstrapped in build/uv (make venv)")
def test_the_uv_install_compiles_bytecode(tmp_path):
    assert _compiled(_build(tmp_path, "uv"), "tinymod")
    assert _compiled(tmp_path / "src", "projmod")


def test_the_pip_install_compiles_bytecode_even_when_pip_is_told_not_to(tmp_path, monkeypatch):
    monkeypatch.setenv("PIP_COMPILE", "false")  # pip alone would leave tinymod uncompiled
    assert _compiled(_build(tmp_path, "pip"), "tinymod")
    assert _compiled(tmp_path / "src", "projmod")


# --- the light commands load no heavy library ---------------------------------------------------------
HEAVY = ("scipy", "pandas", "matplotlib", "seaborn", "nbclient", "nbformat", "jupyter_client")

#: Run ``bbn.cli.main(argv)`` in a fresh interpreter, then print the heavy modules it loaded.
CHILD = """
import contextlib, io, sys
from bbn.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(sys.argv[1:])
    except SystemExit:  # --help
        pass
print(" ".join(sorted({m.split(".")[0] for m in sys.modules} & set(%r))))
""" % (HEAVY,)


@pytest.mark.parametrize("argv", [["--help"], ["agents"], ["run", "--help"], ["data", "--help"]], ids=" ".join)
def test_light_commands_load_neither_scipy_pandas_nor_matplotlib(argv):
    res = subprocess.run([sys.executable, "-c", CHILD, *argv], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "", f"`bbn {' '.join(argv)}` loaded {res.stdout.strip()}"


def test_the_child_sees_a_heavy_import():  # the check above can fail: a data step loads scipy
    probe = CHILD.replace("main(sys.argv[1:])", "import bbn.pipeline.census")
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert "scipy" in res.stdout.split(), res.stdout + res.stderr


def test_help_lists_what_the_registries_hold(capsys):
    from bbn.agents import CONVENTIONS
    from bbn.cli import main
    from bbn.engine.config import EXPERIMENTS
    from bbn.pipeline import STEPS

    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(name in text for name in EXPERIMENTS), text
    assert "--conventions {" + ",".join(CONVENTIONS) + "}" in text
    with pytest.raises(SystemExit):
        main(["data", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert ", ".join(STEPS) in text
