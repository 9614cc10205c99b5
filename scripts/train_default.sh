#!/usr/bin/env bash
# The recipe of the shipped default model (models/default), on 2 CPU cores, resumable at any point:
# re-running it continues each unfinished stage from its last checkpoint and skips finished ones.
#   bash scripts/train_default.sh            # all stages
#   GM_STAGES="diffusion export" bash scripts/train_default.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
PY=.venv/bin/python
SRC="${GM_BANDAI:-$ROOT/../shared/data/bandai-namco}"
DATA="${GM_DATA:-$ROOT/.cache/datasets/bandai}"
RUN="${GM_RUN:-$ROOT/runs/default}"
# The diffusion trains once, on the finished VAEs' latents (2026-12-15; before, it trained after
# vae_specific and diffusion_specific re-fitted its specific level to the later VAE_s).
# vae_specific_waves is in the default list since 2026-12-23 (the shipped VAE_s);
# diffusion_restart and diffusion_specific (not in it) continue the diffusion: tried, not kept
# (docs/MODEL_NOTES.md).
STAGES="${GM_STAGES:-data vae_motion vae_action vae_specific vae_specific_decoder vae_specific_feet vae_specific_feet2 vae_specific_hands vae_specific_waves vae_specific_swing diffusion export}"
# Each VAE level runs its own step budget (the cosine lr spans it); the minutes are only a safety
# cap, set well above the budgets: on a slower machine a tight cap ends a stage early and changes
# the weights (2026-12-15: 0.39 s/step for VAE_s and 0.51 for the diffusion, against
# 0.31 and 0.39 before, hit the old 25- and 35-minute caps at 3,888 and ~4,100 steps).
# The specific level decodes every generated take, so it gets the most steps.
declare -A VAE_STEPS=([motion]="${GM_VAE_STEPS_MOTION:-1200}" [action]="${GM_VAE_STEPS_ACTION:-1800}" [specific]="${GM_VAE_STEPS_SPECIFIC:-4000}")
VAE_MINUTES="${GM_VAE_MINUTES:-45}"
DIFF_STEPS="${GM_DIFF_STEPS:-6000}"
DIFF_MINUTES="${GM_DIFF_MINUTES:-70}"
# Then VAE_s's decoder alone (a warm restart from DEC_LR; the encoder stays bit-identical) to
# DEC_STEPS: its val loss was still falling at the end of the first cosine. diffusion_restart: a warm
# restart of the denoisers, to DIFF_RESTART_STEPS (docs/MODEL_NOTES.md).
DIFF_RESTART_STEPS="${GM_DIFF_RESTART_STEPS:-9000}"
DIFF_RESTART_LR="${GM_DIFF_RESTART_LR:-4e-4}"
DEC_STEPS="${GM_DEC_STEPS:-7000}"
DEC_LR="${GM_DEC_LR:-3e-4}"
# Then the same decoder with the planted-foot loss (FEET_CONFIG: the same model, foot_weight and a
# larger vel_weight), a warm restart from FEET_LR to FEET_STEPS: decoded stance feet glide less.
FEET_STEPS="${GM_FEET_STEPS:-9000}"
FEET_LR="${GM_FEET_LR:-3e-4}"
FEET_CONFIG="${GM_FEET_CONFIG:-configs/vae_small_feet.json}"
# vae_specific_feet2: a second warm restart of that stage, from FEET2_LR to FEET2_STEPS (its val loss
# was still falling at 9,000 and at 12,000 steps; docs/MODEL_NOTES.md).
FEET2_STEPS="${GM_FEET2_STEPS:-16000}"
FEET2_LR="${GM_FEET2_LR:-2e-4}"
# vae_specific_hands: VAE_s with its encoder training again and the wrist-swing loss (HANDS_CONFIG),
# warm restarts "LR:STEPS" in turn: the encoder learns the waves' side-to-side swing, so the latent
# space changes, so the diffusion stage comes after it (docs/MODEL_NOTES.md).
HANDS_CONFIG="${GM_HANDS_CONFIG:-configs/vae_small_hands.json}"
HANDS_RESTARTS="${GM_HANDS_RESTARTS:-3e-4:19000 2e-4:22000 2e-4:27000}"
# vae_specific_waves: VAE_s once more, from vae_specific's final/ with a fresh optimizer (step 0, in
# its own folder RUN/waves), the wave clips drawn 3 times as often (WAVES_CONFIG's train.boost),
# then warm restarts "LR:STEPS"; its final/ then replaces RUN/vae_specific/final (the one it started
# from stays in RUN/waves/from). A new latent space, so the diffusion stage comes after it.
WAVES_CONFIG="${GM_WAVES_CONFIG:-configs/vae_small_waveboost.json}"
WAVES_STEPS="${GM_WAVES_STEPS:-3000}"
WAVES_RESTARTS="${GM_WAVES_RESTARTS:-2e-4:6000}"
# vae_specific_swing: VAE_s's decoder alone once more (encoder, Mean/Std and latent scale kept: the
# latent space stays), from vae_specific's final/ with a fresh optimizer (in RUN/swing), with the
# phase-free wrist-swing term (SWING_CONFIG's swing_weight): the small, fast "feminine" wave flicks,
# which the per-frame losses average away (2026-12-23); its final/ then replaces
# RUN/vae_specific/final (the one it started from stays in RUN/swing/from).
SWING_CONFIG="${GM_SWING_CONFIG:-configs/vae_small_swing.json}"
SWING_STEPS="${GM_SWING_STEPS:-3000}"
SPEC_STEPS="${GM_SPEC_STEPS:-3000}"
SPEC_LR="${GM_SPEC_LR:-5e-4}"
SPEC_RESTARTS="${GM_SPEC_RESTARTS:-3e-4:6000}"   # then warm restarts "LR:STEPS" in turn
# diffusion_specific (optional): only the specific denoiser, re-fitted from the diffusion stage's
# weights to a VAE_s trained after it, e.g. by vae_specific_waves (how the 2026-12-15 model was
# made; the 2026-12-22 candidate).
# The diffusion stage the export reads (default: diffusion_specific when it finished after the
# diffusion stage, else diffusion; export refuses a stage whose VAEs changed since), and the
# classifier-free guidance scale stored in the folder: lower at the motion and specific levels,
# where a high scale made the seeds too alike (MModality; the sweeps in docs/MODEL_NOTES.md: 1.5
# until the motion level read the action nodes, 1.25 since; 2026-12-21)
export_stage() {
  if [[ -n "${GM_EXPORT_DIFFUSION:-}" ]]; then echo "$GM_EXPORT_DIFFUSION"
  elif [[ "$RUN/diffusion_specific/final/manifest.json" -nt "$RUN/diffusion/final/manifest.json" ]]; then echo diffusion_specific
  else echo diffusion; fi
}
CFG_DEFAULT='{"motion": 1.25, "action": 2.5, "specific": 1.25}'
CFG_SCALE="${GM_CFG_SCALE:-$CFG_DEFAULT}"
VAE_CONFIG="${GM_VAE_CONFIG:-configs/vae_small.json}"
DIFF_CONFIG="${GM_DIFF_CONFIG:-configs/diffusion_small.json}"
MODEL_OUT="${GM_MODEL_OUT:-models/default}"
# Extra options (the recipe test uses them for a tiny, seconds-long run of the same stages).
read -r -a BUILD_ARGS <<< "${GM_BUILD_ARGS:-}"
read -r -a TRAIN_ARGS <<< "${GM_TRAIN_ARGS:---threads 2}"
# --resume only where a stage has a checkpoint to continue from.
resume() { [[ -d "$RUN/$1/checkpoint" ]] && echo --resume || true; }
# A warm-restart stage whose checkpoint is already at its target step is finished: skipped (a
# restart cannot end before the step it starts at).
reached() {
  local state="$RUN/$1/checkpoint/state.json"
  [[ -f "$state" ]] && $PY -c 'import json,sys; sys.exit(0 if json.load(open(sys.argv[1]))["state"]["step"] >= int(sys.argv[2]) else 1)' "$state" "$2" \
    && echo "   $1 already at step $2 or beyond: skipped"
}
# A VAE_s stage in its own folder RUN/$1 (vae_specific_waves, vae_specific_swing): it starts from
# vae_specific's final/ (copied once to RUN/$1/from) with a fresh optimizer, or resumes its own
# checkpoint (sets `start`); put_back then puts its final/ in place of RUN/vae_specific/final.
own_folder() {
  [[ -d "$RUN/$1/from" ]] || { mkdir -p "$RUN/$1" && cp -r "$RUN/vae_specific/final" "$RUN/$1/from"; }
  if [[ -d "$RUN/$1/vae_specific/checkpoint" ]]; then start=(--resume); else start=(--init-from "$RUN/$1/from"); fi
}
put_back() { rm -rf "$RUN/vae_specific/final" && cp -r "$RUN/$1/vae_specific/final" "$RUN/vae_specific/final"; }
for stage in $STAGES; do
  echo "== $stage ($(date -u +%H:%M:%S))"
  case "$stage" in
    data) $PY -m core.data build-bandai --src "$SRC" --out "$DATA" "${BUILD_ARGS[@]}" && $PY -m core.data stats "$DATA" ;;
    # (the two decoder stages before vae_*, which would match them too)
    vae_specific_decoder) reached vae_specific "$DEC_STEPS" || $PY -m core.train vae --level specific --config "$VAE_CONFIG" --data "$DATA" --run "$RUN" \
             --resume --decoder-only --restart-lr "$DEC_LR" --max-steps "$DEC_STEPS" --max-minutes "$VAE_MINUTES" \
             "${TRAIN_ARGS[@]}" ;;
    vae_specific_feet) reached vae_specific "$FEET_STEPS" || $PY -m core.train vae --level specific --config "$FEET_CONFIG" --data "$DATA" --run "$RUN" \
             --resume --decoder-only --restart-lr "$FEET_LR" --max-steps "$FEET_STEPS" --max-minutes "$VAE_MINUTES" \
             "${TRAIN_ARGS[@]}" ;;
    vae_specific_feet2) reached vae_specific "$FEET2_STEPS" || $PY -m core.train vae --level specific --config "$FEET_CONFIG" --data "$DATA" --run "$RUN" \
             --resume --decoder-only --restart-lr "$FEET2_LR" --max-steps "$FEET2_STEPS" --max-minutes "$VAE_MINUTES" \
             "${TRAIN_ARGS[@]}" ;;
    vae_specific_hands)
      first=--encoder-too   # the checkpoint before it is decoder-only
      for r in $HANDS_RESTARTS; do
        reached vae_specific "${r#*:}" || $PY -m core.train vae --level specific --config "$HANDS_CONFIG" --data "$DATA" \
          --run "$RUN" --resume $first --restart-lr "${r%%:*}" --max-steps "${r#*:}" --max-minutes "$VAE_MINUTES" "${TRAIN_ARGS[@]}"
        first=
      done ;;
    vae_specific_waves)
      own_folder waves
      waves=($PY -m core.train vae --level specific --config "$WAVES_CONFIG" --data "$DATA" --run "$RUN/waves"
             --max-minutes "$VAE_MINUTES")
      "${waves[@]}" "${start[@]}" --max-steps "$WAVES_STEPS" "${TRAIN_ARGS[@]}"
      for r in $WAVES_RESTARTS; do
        reached waves/vae_specific "${r#*:}" || "${waves[@]}" --resume --restart-lr "${r%%:*}" --max-steps "${r#*:}" "${TRAIN_ARGS[@]}"
      done
      put_back waves ;;
    vae_specific_swing)
      own_folder swing
      reached swing/vae_specific "$SWING_STEPS" || $PY -m core.train vae --level specific --config "$SWING_CONFIG" \
          --data "$DATA" --run "$RUN/swing" --decoder-only --max-minutes "$VAE_MINUTES" "${start[@]}" \
          --max-steps "$SWING_STEPS" "${TRAIN_ARGS[@]}"
      put_back swing ;;
    diffusion_specific)
      spec=($PY -m core.train diffusion --config "$DIFF_CONFIG" --data "$DATA" --run "$RUN" --stage diffusion_specific
            --init-from "$RUN/diffusion/final" --train-levels specific --lr "$SPEC_LR" --max-minutes "$DIFF_MINUTES")
      "${spec[@]}" $(resume diffusion_specific) --max-steps "$SPEC_STEPS" "${TRAIN_ARGS[@]}"
      for r in $SPEC_RESTARTS; do
        reached diffusion_specific "${r#*:}" || "${spec[@]}" --resume --restart-lr "${r%%:*}" --max-steps "${r#*:}" "${TRAIN_ARGS[@]}"
      done ;;
    vae_*) $PY -m core.train vae --level "${stage#vae_}" --config "$VAE_CONFIG" --data "$DATA" \
             --run "$RUN" $(resume "$stage") --max-steps "${VAE_STEPS[${stage#vae_}]}" --max-minutes "$VAE_MINUTES" \
             "${TRAIN_ARGS[@]}" ;;
    # Not in the default list: the VAE stages from a model folder exported with --full (default
    # models/default), for a diffusion retrain on finished VAEs without their 2 h 10 min:
    #   GM_RUN=runs/retrain GM_STAGES="vaes_from_model diffusion export" bash scripts/train_default.sh
    vaes_from_model) $PY -m core.train vaes-from-model --model "${GM_VAES_FROM:-models/default}" --run "$RUN" ;;
    diffusion) $PY -m core.train diffusion --config "$DIFF_CONFIG" --data "$DATA" \
             --run "$RUN" $(resume diffusion) --max-steps "$DIFF_STEPS" --max-minutes "$DIFF_MINUTES" "${TRAIN_ARGS[@]}" ;;
    diffusion_restart) $PY -m core.train diffusion --config "$DIFF_CONFIG" --data "$DATA" --run "$RUN" --resume \
             --restart-lr "$DIFF_RESTART_LR" --max-steps "$DIFF_RESTART_STEPS" --max-minutes "$DIFF_MINUTES" "${TRAIN_ARGS[@]}" ;;
    # --full: the folder keeps every encoder, so it evaluates all VAE levels without this run
    export) $PY -m core.train export --run "$RUN" --out "$MODEL_OUT" --fp16 --full --diffusion-stage "$(export_stage)" \
             --cfg-scale "$CFG_SCALE" ;;
    *) echo "unknown stage $stage" >&2; exit 2 ;;
  esac
done
