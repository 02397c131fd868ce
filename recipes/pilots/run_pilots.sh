# Sourced by the pilot scripts: `run_pilots NAME...` trains each named variant on seeds 101 and 102 side
# by side (ucmr-train-policy "${common[@]}" plus the variant's flags), into $out/<name>_s<seed>, each
# resumable; a run with a DONE file is skipped. The caller sets `out`, `common` and `variants`.
# The water pilots' `common`: the CPU config on the CPU pipeline's water dataset and encoder, validation on
# 32 selection episodes every 250.
water_common=(--config_path recipes/configs/policy_cpu.yaml
  --encoder_path outputs/reproduce/cpu/encoder_ucmr/encoder
  --dataset.root outputs/reproduce/cpu/datasets/water
  --eval.episodes 32 --eval.every_episodes 250 --eval.seed_start 500000)
run_one() {  # name seed
  local dir=$out/$1_s$2
  [[ -f $dir/DONE ]] && return 0
  # shellcheck disable=SC2086
  ucmr-train-policy "${common[@]}" ${variants[$1]} --seed "$2" --output_dir "$dir" > "$dir.log" 2>&1
  touch "$dir/DONE"
}
run_pilots() {  # name...
  mkdir -p "$out"
  for name in "$@"; do
    run_one "$name" 101 & run_one "$name" 102 & wait
  done
}
