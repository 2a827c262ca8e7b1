#!/usr/bin/env bash
# Runs `odip bench` beside the MuJoCo peer scripts of ../shared/peers on this
# machine, in one run, and prints the ratios the issues ask for.
#   bash bench/compare.sh [OUT_DIR]
# Needs the peers' venv (made once here: mujoco 4.0.1, gymnasium 1.4.0) and EGL.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/bench}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
PEERS_SRC=${PEERS_SRC:-../shared/peers}
PEERS=${PEERS:-$HOME/.cache/odip-peers}
if [ ! -x "$PEERS/venv/bin/python" ]; then
  mkdir -p "$PEERS" && cp -r "$PEERS_SRC"/. "$PEERS"/ && chmod -R u+w "$PEERS" && (cd "$PEERS" && ./setup.sh)
fi
cargo build --release --quiet
export MUJOCO_GL=egl
./target/release/odip bench --json > "$OUT/odip.json"
(cd "$PEERS" && ./venv/bin/python bench_physics.py --configs mj --seeds 3 --reps 1 --out "$OUT/mj_physics.json" > "$OUT/mj_physics.log" 2>&1)
(cd "$PEERS" && ./venv/bin/python bench_render.py --engine mj --reps 3 --out "$OUT/mj_render.json" > "$OUT/mj_render.log" 2>&1)
(cd "$PEERS" && ./venv/bin/python bench_env.py --engine mj --skip-vec --reps 2 --out "$OUT/mj_env.json" > "$OUT/mj_env.log" 2>&1)
./target/release/odip bench --json --skip-dataset > "$OUT/odip2.json"
LP_NUM_THREADS=1 RAYON_NUM_THREADS=1 taskset -c 0 ./target/release/odip bench --json --skip-dataset --reps 2 > "$OUT/odip_1core.json"
if python3 -c "import odip" 2>/dev/null; then
  python3 examples/bench_gym.py --reps 3 --out "$OUT/odip_gym.json" > "$OUT/odip_gym.log" 2>&1
fi
python3 bench/compare.py "$OUT"
