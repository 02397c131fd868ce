#!/usr/bin/env bash
# Learning pilots on PourWater (issue 30, "learning that converges"), selection seeds only (validation
# curve from 500000; training seeds 101, 102), the CPU config's 2,000 episodes, on the CPU pipeline's
# water dataset and encoder (dvc repro cpu_encoder_ucmr_water): the CPU config as committed, CleanRL's
# linear learning-rate anneal, and the anneal with twice the rollout per PPO update (4 rounds x 8 envs
# = 32 episodes = 320 steps; 2,016 episodes, a whole number of updates). Rerunning resumes each run;
# finished runs are skipped. Then the table:
#   ucmr-pilot-table --runs '[...]' --out results/policy_cpu_pilots_learning_water
set -euo pipefail
out=${OUT:-outputs/pilots/water}
# shellcheck source=recipes/pilots/run_pilots.sh
source "$(dirname "$0")/run_pilots.sh"
common=("${water_common[@]}")
declare -A variants=(
  [config]=""
  [anneal]="--ppo.anneal_lr true"
  [anneal_rounds4]="--ppo.anneal_lr true --rounds_per_iteration 4 --episodes 2016"  # a multiple of 32
)
# shellcheck disable=SC2086
run_pilots ${PILOTS:-config anneal anneal_rounds4}
