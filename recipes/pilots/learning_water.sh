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
common=(--config_path recipes/configs/policy_cpu.yaml
  --encoder_path outputs/reproduce/cpu/encoder_ucmr/encoder
  --dataset.root outputs/reproduce/cpu/datasets/water
  --eval.episodes 32 --eval.every_episodes 250 --eval.seed_start 500000)
declare -A variants=(
  [config]=""
  [anneal]="--ppo.anneal_lr true"
  [anneal_rounds4]="--ppo.anneal_lr true --rounds_per_iteration 4 --episodes 2016"  # a multiple of 32
)
run() {  # name seed
  local dir=$out/$1_s$2
  [[ -f $dir/DONE ]] && return 0
  # shellcheck disable=SC2086
  ucmr-train-policy "${common[@]}" ${variants[$1]} --seed "$2" --output_dir "$dir" > "$dir.log" 2>&1
  touch "$dir/DONE"
}
mkdir -p "$out"
for name in ${PILOTS:-config anneal anneal_rounds4}; do
  run "$name" 101 & run "$name" 102 & wait
done
