#!/usr/bin/env bash
# Regenerate leaderboards/contributed/lsbench-example/tiny.json the way an outside
# contributor would: install the example plugin (plugins/example/) as a distribution into
# a scratch target, run the tiny suite with it into a scratch store, export the suite.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${PYTHON:-$root/.venv/bin/python}"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
cp -r "$root/plugins/example" "$scratch/source"
rm -rf "$scratch/source/build" "$scratch/source"/*.egg-info
"$python" -m pip install --no-deps --no-build-isolation --no-index --quiet \
    --target "$scratch/site" "$scratch/source"
export PYTHONPATH="$scratch/site" LSBENCH_STORE="$scratch/store.sqlite"
"$python" -m lsbench.cli run --suite "$root/docs/tutorial/tiny.json" --quiet \
    --approximator example-ridge --approximator euler-lotka --format md
"$python" -m lsbench.cli export --suite "$root/docs/tutorial/tiny.json" \
    --out "$root/leaderboards/contributed/lsbench-example/tiny.json"
