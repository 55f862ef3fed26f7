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
# A working interpreter named $1 (python3.X): on PATH, or one that pyenv has installed but does not
# put on PATH (its shims serve only the selected versions).
find_python() {
  local name=$1 candidate
  if command -v "$name" >/dev/null 2>&1 && "$name" -c 'import sys' >/dev/null 2>&1; then
    command -v "$name"; return
  fi
  if command -v pyenv >/dev/null 2>&1; then
    for candidate in "$(pyenv root)"/versions/"${name#python}"*/bin/"$name"; do
      if [ -x "$candidate" ] && "$candidate" -c 'import sys' >/dev/null 2>&1; then echo "$candidate"; return; fi
    done
  fi
}

declare -a summary
status=0
for name in $pythons; do
  py=$(find_python "$name")
  if [ -z "$py" ]; then
    echo "test-python: $name not found, skipped"
    summary+=("$name: not found, skipped")
    continue
  fi
  echo "test-python: found $name ($("$py" --version 2>&1), $py)"
  venv="$envs/$name"
  rm -rf "$venv"
  if ! "$py" -m venv "$venv" || ! "$venv/bin/python" -m pip install --quiet --upgrade pip \
       || ! "$venv/bin/python" -m pip install --quiet "$repo[test]"; then
    echo "test-python: $name: the install failed"
    summary+=("$name: install FAILED")
    status=1
    continue
  fi
  log="$envs/$name.log"
  if "$repo/tools/test-installed.sh" "$venv/bin/python" 2>&1 | tee "$log"; then
    summary+=("$name: $(tail -n 1 "$log")")
  else
    summary+=("$name: FAILED: $(tail -n 1 "$log")")
    status=1
  fi
done
echo
echo "test-python summary:"
printf '  %s\n' "${summary[@]}"
exit $status
