#!/usr/bin/env bash
# The main job on a fresh machine: set up .venv, then generate the demo take with the embedded
# default model (models/default) and write a .blend, a BVH and a picture into out/demo/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
PROMPT="${GM_DEMO_PROMPT:-a person walks forward, then raises both arms, and bows}"
OUT="${GM_DEMO_OUT:-$ROOT/out/demo}"
mkdir -p "$OUT"
.venv/bin/python blender_ops/batch.py -- --prompt "$PROMPT" --seed 0 --out "$OUT" --blend --bvh --png "$@"
# The same prompt and seed with the "raise" action's guidance off (top) and strong (bottom).
.venv/bin/python -m core.render_preview --prompt "$PROMPT" --seed 0 --compare-lambda raise=0,raise=1 --out "$OUT/lambda_compare.png"
echo "demo: wrote $(ls "$OUT" | tr '\n' ' ')into $OUT"
