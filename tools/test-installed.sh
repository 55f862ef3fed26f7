#!/usr/bin/env bash
# Run the test suite against an INSTALLED tpf, from outside the source tree.
#   tools/test-installed.sh PYTHON [pytest args (default: tests)]
# PYTHON is the interpreter of an environment where tpf is installed (not editable).
# The tests and data/ are copied into a temporary directory and pytest runs there, so
# `import tpf` can only find the installed package. The pytest settings are read from
# this repository's pyproject.toml. nbval and the browser checks are not run here.
set -euo pipefail
py=$1; shift
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/tpf-installed.XXXXXX")
trap 'rm -rf "$work"' EXIT
cp -r "$repo/tests" "$repo/data" "$work/"
rm -rf "$work/tests/browser"
cd "$work"
where=$("$py" -c 'import tpf, sys; print(tpf.__file__)')
case "$where" in
  "$repo"/tpf/*) echo "tpf is imported from the source tree ($where), not from an installed copy" >&2; exit 1;;
esac
echo "$("$py" --version) - tpf $("$py" -c 'import tpf; print(tpf.__version__)') from $where"
"$py" -c 'import importlib.metadata as m
print("  " + ", ".join(f"{d} {m.version(d)}" for d in ("numpy", "scipy", "matplotlib", "numba", "filterpy",
      "rerun-sdk", "tqdm", "casadi", "pytest", "hypothesis")))'
MPLBACKEND=Agg "$py" -m pytest -c "$repo/pyproject.toml" --rootdir "$work" -p no:cacheprovider -q "${@:-tests}"
