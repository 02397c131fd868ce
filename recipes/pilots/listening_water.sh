#!/usr/bin/env bash
# Pilots on PourWater (issues 29 and 30), selection seeds only (validation curve from 500000; training
# seeds 101, 102), the CPU config's 2,000 episodes, on the CPU pipeline's water dataset and encoder
# (dvc repro cpu_encoder_ucmr_water). On that encoder Eq. 4 learns to pour everything
# (results/policy_cpu_pilots_learning_water.md); here the listening audio term with the image term
# (the demos' final heard fill, the pour-out penalty), on the paper's actor (image features) and on an
# actor that also takes the clock and the joints, and Eq. 4 on that actor; then, on the clocked actor, a
# triple pour-out penalty, CleanRL's entropy coefficient, and CleanRL's LR anneal over twice the
# budget (4,000 episodes), and Eq. 4 on that budget. Rerunning resumes each run;
# finished runs are skipped. Then the table:
#   ucmr-pilot-table --runs '[...]' --out results/policy_cpu_pilots_listening_water
set -euo pipefail
out=${OUT:-outputs/pilots/water_listening}
# shellcheck source=recipes/pilots/run_pilots.sh
source "$(dirname "$0")/run_pilots.sh"
common=("${water_common[@]}")
heard="--reward.audio_term listening --reward.listening_target final"
listening="$heard --reward.pour_out_penalty 1"
clock="--actor_inputs features+clock+state"
declare -A variants=(
  [listening]="$listening"
  [listening_clock]="$listening $clock"
  [eq4_clock]="$clock"
  [listening_clock_pen3]="$heard --reward.pour_out_penalty 3 $clock"
  [listening_clock_ent01]="$listening $clock --ppo.ent_coef 0.01"  # CleanRL's entropy coefficient
  [listening_clock_anneal_4000]="$listening $clock --ppo.anneal_lr true --episodes 4000"  # twice the budget
  [eq4_clock_anneal_4000]="$clock --ppo.anneal_lr true --episodes 4000"  # Eq. 4 on the same budget
)
# shellcheck disable=SC2086
run_pilots ${PILOTS:-listening listening_clock eq4_clock}
