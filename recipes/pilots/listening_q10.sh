#!/usr/bin/env bash
# Training pilots at the smallest quantitative target (10 % of the cup), validation episodes only
# (eval seeds from 500000; training seeds 101, 102): Eq. 4's formant cosine against the listening term,
# the latter with its error a fraction of the cup ("cup") and of the demos' pour ("demo_fill"), and at the
# setting results/reward_landscape_cpu_quantitative_10.json ranks first.
# Needs the CPU pipeline's quantitative dataset and encoder (dvc repro cpu_encoder_ucmr_quantitative).
# Rerunning resumes each run from its checkpoint; finished runs are skipped. Then the table:
#   ucmr-pilot-table --runs '[...]' --out results/policy_cpu_pilots_listening_q10
# The longer pilots: EPISODES=2000 SELF_BC_START=1000 OUT=outputs/pilots/q10_2000 \
#   PILOTS="listening_chosen_image formants" recipes/pilots/listening_q10.sh
#   (table: results/policy_cpu_pilots_listening_q10_2000)
set -euo pipefail
out=${OUT:-outputs/pilots/q10}
common=(--config_path recipes/configs/policy_cpu.yaml
  --encoder_path outputs/reproduce/cpu/encoder_ucmr_quantitative/encoder
  --dataset.root outputs/reproduce/cpu/datasets/quantitative
  --env.task quantitative --env.target_fraction 0.1
  --episodes "${EPISODES:-1008}" --self_bc.start_episode "${SELF_BC_START:-512}" --eval.episodes 32 --eval.every_episodes 250 --eval.seed_start 500000)
declare -A variants=(
  [formants]=""
  [listening]="--reward.audio_term listening"
  [listening_final_pour]="--reward.audio_term listening --reward.listening_target final --reward.listening_scale demo_fill"
  [listening_aligned_pour]="--reward.audio_term listening --reward.listening_scale demo_fill"
  # the setting the 10 % landscape ranks first (final target, no pour-out penalty; listening alone, and with
  # the image term), scaled by the demos' pour; and alone with a third of the pour-out penalty (the first
  # setting's pilots poured about the target into the cup and spilled more beside it)
  [listening_chosen]="--reward.variant audio --reward.gamma_audio 1.0 --reward.audio_term listening --reward.listening_target final --reward.pour_out_penalty 0 --reward.listening_scale demo_fill"
  [listening_chosen_penalty]="--reward.variant audio --reward.gamma_audio 1.0 --reward.audio_term listening --reward.listening_target final --reward.pour_out_penalty 0.3 --reward.listening_scale demo_fill"
  [listening_chosen_image]="--reward.audio_term listening --reward.listening_target final --reward.pour_out_penalty 0 --reward.listening_scale demo_fill"
)
# shellcheck source=recipes/pilots/run_pilots.sh
source "$(dirname "$0")/run_pilots.sh"
# shellcheck disable=SC2086
run_pilots ${PILOTS:-formants listening listening_final_pour listening_aligned_pour}
