#!/usr/bin/env bash
# The quick test selection under every supported Python found on PATH (`make test-matrix`).
# Each interpreter gets its own environment, build/venv-X.Y, made by env/venv.sh like .venv.
#
#   env/test-matrix.sh PYTEST-ARGS...
set -uo pipefail

summary=() failed=0 found=0
for minor in 3.11 3.12 3.13; do
    python=python$minor
    if ! "$python" -c '' 2>/dev/null; then
        summary+=("Python $minor: not found on PATH, skipped")
        continue
    fi
    found=$((found + 1))
    venv=build/venv-$minor
    if ! env/venv.sh "$venv" "$python"; then
        summary+=("Python $minor: environment could not be built")
        failed=1
        continue
    fi
    version=$("$venv/bin/python" -c 'import platform; print(platform.python_version())')
    echo "== Python $version: $venv/bin/python -m pytest $*"
    start=$SECONDS
    log=$(mktemp)
    "$venv/bin/python" -m pytest "$@" 2>&1 | tee "$log"
    rc=${PIPESTATUS[0]}
    last=$(grep -E '[0-9]+ (passed|failed|error)' "$log" | tail -n 1)
    rm -f "$log"
    summary+=("Python $version: ${last:-no result line} ($((SECONDS - start)) s, exit $rc)")
    [[ $rc == 0 ]] || failed=1
done
echo "== test-matrix"
printf '%s\n' "${summary[@]}"
if [[ $found == 0 ]]; then
    echo "no supported Python (3.11 to 3.13) on PATH" >&2
    exit 1
fi
exit $failed
