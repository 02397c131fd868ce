# Self-BC PPO at CPU scale: the paper's algorithm and hyperparameters, a smaller episode budget.
# One run (one seed, 2,000 episodes) took 10-12 min with two runs side by side on the 2 cores of the
# dev machine; the 5-seed x {with, without Self-BC} result (recipes.policy_results) about an hour.
#   ucmr-train-policy --config_path recipes/configs/policy_cpu.yaml \
#       --encoder_path outputs/encoder_cpu/encoder --dataset.root outputs/datasets/cpu/water
env:
  task: water
  cup: white_200ml
  image_size: 64             # data_cpu.yaml renders 64 x 64 frames, what encoder_cpu.yaml trains on
  num_envs: 8
  vector: sync
reward:                      # chosen on validation seeds (docs/policy.md, "Choosing the reward")
  variant: multimodal
  gamma_audio: 0.5
  gamma_image: 0.5
  alignment: progress
  window: 0.0
  center_image: false
  combine: max
ppo:
  gamma: 0.99                # paper §4.1.3
  lr: 0.001                  # paper 1e-4 over 10,000 episodes; at 2,000 the validation return rose
                             #   fastest with 1e-3 (pilots 1e-4 / 3e-4 / 1e-3, seed 100)
  anneal_lr: false           # CleanRL anneals; the committed CPU result ran at a constant rate
  ent_coef: 0.05             # CleanRL 0.01: 3 of 5 seeds settled on a thin pour by 1,000 episodes;
                             #   0.05 reached 88 / 69 % validation success at 2,000 (seeds 101, 102),
                             #   0.1 ended at 34 / 9 % (docs/policy.md, "Exploration")
self_bc:
  enabled: true
  mode: step                 # Alg. 1, lines 11-12
  start_episode: 1000        # paper: 5,000 of 10,000 episodes; here half of the budget too
  min_pool: 1000             # paper §4.1.3
  epochs: 5
  batch_size: 32
  lr: 0.0004
gaifo:                       # method: gaifo (docs/baselines.md)
  hidden_dims: [32, 32]
  lr: 0.001
  updates_per_iteration: 2
  batch_size: 128
curriculum:                  # method: acgd (docs/baselines.md); the authors' mechanics, rescaled
  step: 0.02                 #   authors' code 0.002 per update with 150-step episodes
  spread: 0.1
  window: 20
  raise_above: 0.6
  lower_below: 0.4
  success_image_sim: 0.889   # ACGD's own success signal, chosen on validation seeds
                             #   (results/reward_landscape_cpu_water.md, last table)
episodes: 2000               # paper: 10,000
rounds_per_iteration: 2      # 16 episodes per PPO update
eval:
  every_episodes: 250
  episodes: 32
  seed_start: 500000
output_dir: outputs/policy_cpu/seed0
