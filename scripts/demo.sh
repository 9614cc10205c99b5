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
# The model alone walks and bows but drops the raise between them. The walk's and the raise's
# sliders at 1, each action pulling only its own stretch (the shipped model's placement, "λ Pulls:
# Own Stretch" in the panel; named here so the demo says what it shows), give the three in order.
# With GM_DEMO_PROMPT set, GM_DEMO_LAMBDA (VERB=W+VERB=W) and GM_DEMO_COMPARE (VERB=A,VERB=B) name
# its actions.
if [ -z "${GM_DEMO_PROMPT:-}" ]; then
    LAMBDA="${GM_DEMO_LAMBDA-walk=1+raise=1}" COMPARE="${GM_DEMO_COMPARE-raise=0,raise=1}"
else
    LAMBDA="${GM_DEMO_LAMBDA:-}" COMPARE="${GM_DEMO_COMPARE:-}"
fi
.venv/bin/python blender_ops/batch.py -- --prompt "$PROMPT" --seed 0 --placement timed \
    ${LAMBDA:+--lambda "$LAMBDA"} --out "$OUT" --blend --bvh --png "$@"
# The same prompt, seed and sliders with one action's λ at two settings (top: the raise off, bottom: at 1).
if [ -n "$COMPARE" ]; then
    .venv/bin/python -m core.render_preview --prompt "$PROMPT" --seed 0 --placement timed \
        ${LAMBDA:+--lambda "$LAMBDA"} --compare-lambda "$COMPARE" --panels 12 --out "$OUT/lambda_compare.png"
fi
echo "demo: wrote $(ls "$OUT" | tr '\n' ' ')into $OUT"
