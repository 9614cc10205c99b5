#!/usr/bin/env bash
# The Bandai-Namco + CMU fine-tune of a trained model folder (default: models/default), resumable:
# re-running it skips finished stages and continues an unfinished one from its checkpoint.
#   bash scripts/train_cmu.sh
#   GM_FROM=models/candidates/2026-12-24-cmu GM_RUN=runs/cmu2 bash scripts/train_cmu.sh   # go on from a candidate
#   GM_RUN=runs/cmu2 GM_STAGES=diffusion GM_DIFF_RESTART_LR=5e-4 GM_DIFF_STEPS=15500 bash scripts/train_cmu.sh
#                                             # a finished diffusion stage further, with a warm restart
# Stages: data (both builds, joined), VAE_s / VAE_a / VAE_m fine-tuned on the joined data from FROM's
# VAEs (encoder too: the shipped VAEs reconstruct CMU clips at 12-17 cm), the diffusion from FROM's
# GAT and denoisers on the new latents, export (fp16, --full so a later run can start from it).
# Step budgets are the cosine's length; the minutes cap each stage (2-core figures in
# docs/experiments/2026-12-24-cmu.md).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
PY=.venv/bin/python
FROM="${GM_FROM:-models/default}"
RUN="${GM_RUN:-runs/cmu}"
OUT="${GM_MODEL_OUT:-models/candidates/cmu}"
BANDAI="${GM_BANDAI_DATA:-.cache/datasets/bandai}"
CMU="${GM_CMU_DATA:-.cache/datasets/cmu}"
DATA="${GM_DATA:-.cache/datasets/both}"
STAGES="${GM_STAGES:-data vae_specific vae_action vae_motion diffusion export}"
declare -A STEPS=([specific]="${GM_VAE_STEPS_SPECIFIC:-3600}" [action]="${GM_VAE_STEPS_ACTION:-2000}" [motion]="${GM_VAE_STEPS_MOTION:-1600}")
declare -A MINUTES=([specific]="${GM_VAE_MINUTES_SPECIFIC:-21}" [action]="${GM_VAE_MINUTES_ACTION:-10}" [motion]="${GM_VAE_MINUTES_MOTION:-7}")
declare -A CONFIG=([specific]=configs/vae_cmu_specific.json [action]=configs/vae_cmu.json [motion]=configs/vae_cmu.json)
THREADS="${GM_THREADS:-2}"

has() { [[ " $STAGES " == *" $1 "* ]]; }

if has data; then
  $PY -m core.data build-bandai --src ../shared/data/bandai-namco --out "$BANDAI"
  $PY -m core.data build-cmu --src ../shared/data/cmu-mocap --out "$CMU"
  [[ -f "$DATA/meta.json" ]] || $PY -m core.data combine "$BANDAI" "$CMU" --out "$DATA"
fi
[[ -d "$RUN/from/vae_specific/final" ]] || $PY -m core.train vaes-from-model --model "$FROM" --run "$RUN/from"
for lvl in specific action motion; do
  has "vae_$lvl" || continue
  d="$RUN/ft_$lvl"
  [[ -f "$d/done" ]] && continue
  if [[ -d "$d/vae_$lvl/checkpoint" ]]; then
    $PY -m core.train vae --level $lvl --config "${CONFIG[$lvl]}" --data "$DATA" --run "$d" --resume \
      --max-steps "${STEPS[$lvl]}" --max-minutes "${MINUTES[$lvl]}" --threads "$THREADS"
  else
    $PY -m core.train vae --level $lvl --config "${CONFIG[$lvl]}" --data "$DATA" --run "$d" \
      --init-from "$RUN/from/vae_$lvl/final" --max-steps "${STEPS[$lvl]}" --max-minutes "${MINUTES[$lvl]}" --threads "$THREADS"
  fi
  touch "$d/done"
done
if has diffusion; then
  mkdir -p "$RUN/diff"
  for lvl in motion action specific; do
    src="$RUN/ft_$lvl/vae_$lvl"; [[ -d "$src/final" ]] || src="$RUN/from/vae_$lvl"   # a level not fine-tuned stays FROM's
    [[ -e "$RUN/diff/vae_$lvl" ]] || cp -r "$src" "$RUN/diff/vae_$lvl"
  done
  resume=(); [[ -d "$RUN/diff/diffusion/checkpoint" ]] && resume=(--resume)
  # GM_DIFF_RESTART_LR: going on past the end of a finished cosine, a new warm-up + cosine to GM_DIFF_STEPS.
  [[ -n "${GM_DIFF_RESTART_LR:-}" && ${#resume[@]} -gt 0 ]] && resume+=(--restart-lr "$GM_DIFF_RESTART_LR")
  $PY -m core.train diffusion --config configs/diffusion_small.json --data "$DATA" --run "$RUN/diff" --init-from "$FROM" \
    --lr "${GM_DIFF_LR:-4e-4}" --max-steps "${GM_DIFF_STEPS:-2600}" --max-minutes "${GM_DIFF_MINUTES:-28}" --threads "$THREADS" "${resume[@]}"
fi
if has export; then
  $PY -m core.train export --run "$RUN/diff" --out "$OUT" --fp16 --full --diffusion-stage diffusion \
    --cfg-scale '{"motion": 1.25, "action": 2.5, "specific": 1.25}'
fi
