#!/usr/bin/env bash
# sono-bo vs scikit-optimize vs BoTorch: BO iteration time at n = 10, 25, 50 (d = 3) and
# evaluations to q* >= 0.9 on P0-P2, in one go; prints one table. Run from the repository root:
#   hil-tests/world/bench/run.sh [PYTHON] [SEEDS] [REPS]
# PYTHON: a venv with requirements.txt (default /work/venv-bench/bin/python).
set -euo pipefail
PY=${1:-/work/venv-bench/bin/python}
SEEDS=${2:-3}
REPS=${3:-10}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-/work/target-eval}
cargo build --release -q -p sono-hil
BIN="$CARGO_TARGET_DIR/release/sono-hil"
OUT=${BENCH_OUT:-$(mktemp -d)}
PH="hil-tests/phantoms/P0.toml hil-tests/phantoms/P1.toml hil-tests/phantoms/P2.toml"
# P0-P2 have their optimum 5 mm from the centre of the box, where a zero-prior sono-bo scan
# starts: random variants (not the demonstrations' 7001-7006) put the bladder elsewhere.
# (9006's best q* is 0.897 < 0.9, so it is left out.)
for s in 9001 9002 9003 9004 9005 9007; do
    "$BIN" bench-bo variant --seed $s --out "$OUT/V$s.toml"
    PH="$PH $OUT/V$s.toml"
done
"$BIN" bench-bo iteration --phantom hil-tests/phantoms/P1.toml --reps 30 \
    --history-out "$OUT/history.json" > "$OUT/sono-bo-iteration.json"
# shellcheck disable=SC2086
"$PY" hil-tests/world/bench/bo_baselines.py --sono-hil "$BIN" \
    --sono-rows "$OUT/sono-bo-iteration.json" --history "$OUT/history.json" \
    --phantoms $PH --seeds "$SEEDS" --reps "$REPS" --out "$OUT/bench.json"
echo "all numbers: $OUT/bench.json"
