#!/usr/bin/env bash
# Create, or rebuild, a virtual environment from the pinned environment file.  The Makefile calls it
# before every target that needs .venv; it returns at once when the environment is current.
#
#   env/venv.sh VENV PYTHON
#
# VENV is rebuilt from scratch, with a one-line message saying why, when the interpreter (version or
# path), the environment file or pyproject.toml differ from the ones it was built from, or when the
# last build did not finish.  The record of a build (VENV/.bbn-env) is written only after the
# install succeeded, and a failed or interrupted install removes VENV, so no later target runs in a
# half-built environment.
#
# Environment file: env/environment-X.Y.txt for Python X.Y if that file exists, else environment.txt.
# Installer (INSTALLER=uv, the default): uv, pinned at UV_VERSION and installed with pip into UV_HOME
# (build/uv) the first time unless that version is on PATH; when uv cannot be installed or fails,
# plain pip.  INSTALLER=pip uses pip only.  Either way every installed module, and the project's own
# under src/, is compiled to bytecode at install time, so a command started with
# PYTHONDONTWRITEBYTECODE=1 (or from a read-only venv) does not compile numpy, scipy, pandas or the
# package from source at each start.
set -euo pipefail

venv=${1:?usage: env/venv.sh VENV PYTHON}
python=${2:-}
installer=${INSTALLER:-uv}
uv_version=${UV_VERSION:-0.13.15}
uv_home=${UV_HOME:-build/uv}
stamp=$venv/.bbn-env

if [[ -z $python ]]; then
    echo "no Python 3.11, 3.12 or 3.13 found on PATH: install one, or name it with PYTHON=/path/to/python3.X" >&2
    exit 1
fi
# One line: version, real path of the interpreter, and the environment file it should use.
info=$("$python" -c 'import os, sys
v = sys.version_info
print(f"{v[0]}.{v[1]}.{v[2]}", os.path.realpath(sys.executable), f"{v[0]}.{v[1]}")' 2>/dev/null) || {
    echo "PYTHON=$python does not run; name a Python 3.11 to 3.13 with PYTHON=" >&2
    exit 1
}
read -r version exe minor <<<"$info"
case $minor in
    3.11 | 3.12 | 3.13) ;;
    *) echo "PYTHON=$python is Python $version; this project supports Python 3.11 to 3.13" >&2; exit 1 ;;
esac
envfile=environment.txt
[[ -f env/environment-$minor.txt ]] && envfile=env/environment-$minor.txt
sha() { sha256sum "$1" | cut -c1-16; }
key="python=$version exe=$exe env=$envfile:$(sha "$envfile") pyproject.toml:$(sha pyproject.toml) bytecode=compiled"

if [[ -f $stamp && "$(<"$stamp")" == "$key" ]] && "$venv/bin/python" -c '' 2>/dev/null; then
    exit 0  # current
fi

if [[ -e $venv ]]; then
    old=$(cat "$stamp" 2>/dev/null || true)
    field() { tr ' ' '\n' <<<"$1" | sed -n "s/^$2=//p"; }
    if [[ -z $old ]]; then
        reason="its last install did not finish"
    elif [[ $(field "$old" python) != "$version" || $(field "$old" exe) != "$exe" ]]; then
        reason="it was built with Python $(field "$old" python) ($(field "$old" exe)), not $version ($exe)"
    elif [[ $(field "$old" env) != "$envfile:"* ]]; then
        reason="it was built from $(field "$old" env | cut -d: -f1), and Python $minor uses $envfile"
    elif [[ $(field "$old" env) != "$envfile:$(sha "$envfile")" ]]; then
        reason="$envfile changed"
    elif ! "$venv/bin/python" -c '' 2>/dev/null; then
        reason="its interpreter no longer runs"
    elif [[ $(field "$old" bytecode) != compiled ]]; then
        reason="it was built without compiled bytecode"
    else
        reason="pyproject.toml changed"
    fi
    echo "rebuilding $venv: $reason"
else
    echo "creating $venv with Python $version from $envfile"
fi
rm -rf "$venv"
trap 'rm -rf "$venv"; echo "interrupted: $venv removed" >&2; exit 130' INT TERM

start=$SECONDS
uv_bin=$uv_home/bin/uv
get_uv() {
    if [[ $("$uv_bin" --version 2>/dev/null) != "uv $uv_version"* ]] &&
        [[ $(uv --version 2>/dev/null) == "uv $uv_version"* ]]; then
        uv_bin=$(command -v uv)  # the pinned version is already on PATH
    fi
    [[ -x $uv_bin ]] && [[ $("$uv_bin" --version 2>/dev/null) == "uv $uv_version"* ]] && return 0
    rm -rf "$uv_home"
    "$python" -m venv "$uv_home" &&
        "$uv_home/bin/python" -m pip install --quiet --disable-pip-version-check "uv==$uv_version"
}
with_uv() {
    "$uv_bin" venv --quiet --python "$exe" "$venv" &&
        VIRTUAL_ENV=$venv "$uv_bin" pip install --quiet --compile-bytecode --python "$venv/bin/python" -r "$envfile"
}
with_pip() {
    "$python" -m venv "$venv" &&
        "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$envfile" &&
        compile_site_packages
}
# pip compiles what it installs unless a setting says otherwise (PIP_COMPILE=false, a config file): compile again,
# quietly (a file that does not compile, such as a Python-2 test fixture in a package, is skipped).
compile_site_packages() {
    local site
    site=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])') &&
        { "$venv/bin/python" -m compileall -q -j 0 "$site" >/dev/null || true; }
}

used=pip
if [[ $installer == uv ]]; then
    if get_uv && with_uv; then
        used="uv $uv_version"
    else
        echo "uv $uv_version could not install $venv; installing with pip instead" >&2
        rm -rf "$venv"
        with_pip || { rm -rf "$venv"; echo "install failed: $venv removed" >&2; exit 1; }
    fi
else
    with_pip || { rm -rf "$venv"; echo "install failed: $venv removed" >&2; exit 1; }
fi
# The project's own modules (installed in editable mode from src/) too: a module edited later is
# compiled again from its source, as Python checks each bytecode file against its source.
if [[ -d src ]]; then
    "$venv/bin/python" -m compileall -q src >/dev/null || true
fi
echo "$key" >"$stamp"
echo "$venv ready in $((SECONDS - start)) s ($used, Python $version, $envfile)"
