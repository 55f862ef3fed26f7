#!/usr/bin/env bash
# `make test-python`: the test suite on every Python the package supports that this machine has.
# For each interpreter: a fresh virtual environment, `pip install ".[test]"` (not editable; the
# newest versions that the ranges of pyproject.toml allow), then pytest from outside the source
# tree (tools/test-installed.sh). Missing interpreters are skipped with a message.
#   tools/test-python.sh [python3.11 python3.12 ...]
set -uo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
pythons=${*:-python3.11 python3.12 python3.13}
envs="$repo/.venv-test"
mkdir -p "$envs"
declare -a summary
status=0
for py in $pythons; do
  if ! command -v "$py" >/dev/null 2>&1 || ! "$py" -c 'import sys' >/dev/null 2>&1; then
    echo "test-python: $py not found, skipped"
    summary+=("$py: not found, skipped")
    continue
  fi
  echo "test-python: found $py ($("$py" --version 2>&1), $(command -v "$py"))"
  venv="$envs/$py"
  rm -rf "$venv"
  if ! "$py" -m venv "$venv" || ! "$venv/bin/python" -m pip install --quiet --upgrade pip \
       || ! "$venv/bin/python" -m pip install --quiet "$repo[test]"; then
    echo "test-python: $py: the install failed"
    summary+=("$py: install FAILED")
    status=1
    continue
  fi
  log="$envs/$py.log"
  if "$repo/tools/test-installed.sh" "$venv/bin/python" 2>&1 | tee "$log"; then
    summary+=("$py: $(tail -n 1 "$log")")
  else
    summary+=("$py: FAILED: $(tail -n 1 "$log")")
    status=1
  fi
done
echo
echo "test-python summary:"
printf '  %s\n' "${summary[@]}"
exit $status
