#!/usr/bin/env bash
# The Python environment benches (actor/python/bench/bench_envs.py --panda) of two
# commits in the same minutes: each commit's wheel is built in a worktree and unpacked
# onto PYTHONPATH, then the rounds alternate BEFORE, AFTER. The bench script is this
# checkout's, for both.
#
#   scripts/python-bench-before-after.sh BEFORE AFTER [ROUNDS=4] [SCALE=5]
#
# PYTHON names an interpreter with numpy, gymnasium, panda-gym and maturin
# (default target/ci-venv/bin/python, as .ci/run makes it, plus `pip install panda-gym
# maturin`). Prints one line per figure: `ROUND SIDE {"bench": ...}`.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { echo "usage: $0 BEFORE AFTER [ROUNDS] [SCALE]" >&2; exit 2; }
before=$1 after=$2 rounds=${3:-4} scale=${4:-5}
py=${PYTHON:-target/ci-venv/bin/python}
maturin="$(dirname "$py")/maturin"
[ -x "$maturin" ] || { echo "$0: no maturin beside $py (pip install maturin)" >&2; exit 1; }
work=$(mktemp -d)
cleanup() {
  for side in before after; do git worktree remove --force "$work/$side-src" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT
export CARGO_TARGET_DIR="$PWD/target"
for side in before after; do
  rev=${!side}
  git worktree add -q --detach "$work/$side-src" "$rev"
  (cd "$work/$side-src" && VIRTUAL_ENV="$(dirname "$(dirname "$py")")" "$maturin" build -q --release \
    -m actor/python/Cargo.toml -o "$work/$side-wheel" >&2)
  mkdir "$work/$side"
  python3 -m zipfile -e "$work/$side-wheel"/*.whl "$work/$side"
done
for r in $(seq "$rounds"); do
  for side in before after; do
    RAYON_NUM_THREADS=1 PYTHONPATH="$work/$side" "$py" actor/python/bench/bench_envs.py \
      --scale "$scale" --panda | sed "s/^/$r $side /"
  done
done
