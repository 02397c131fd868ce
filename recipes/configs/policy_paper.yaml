# Self-BC PPO at the paper's scale (§4.1.3, §4.2): 10,000 episodes, Self-BC after 5,000, ResNet50
# UCMR features from 244 px frames. Meant for a machine with a GPU and many cores.
#   ucmr-train-policy --config_path recipes/configs/policy_paper.yaml \
#       --encoder_path outputs/encoder_paper/encoder --dataset.root outputs/datasets/paper/water
env:
  task: water
  cup: white_200ml
  image_size: 244            # paper §4.1.1
  num_envs: 20
  vector: async
reward:
  variant: multimodal
  gamma_audio: 0.5
  gamma_image: 0.5
  alignment: progress       # chosen on validation at CPU scale; rerun recipes.reward_landscape and
  window: 0.0                #   a pilot with the paper-scale encoder before a paper-scale run
  combine: max
ppo:
  gamma: 0.99
  lr: 0.0001
self_bc:
  enabled: true
  mode: step
  start_episode: 5000
  min_pool: 1000
  epochs: 5
  batch_size: 32
  lr: 0.0004
gaifo:                       # method: gaifo (docs/baselines.md)
  hidden_dims: [32, 32]
  lr: 0.001
  updates_per_iteration: 2
  batch_size: 128
curriculum:                  # method: acgd (docs/baselines.md)
  step: 0.004                # the whole range in ~250 of the 500 updates (authors' code: 0.002)
  spread: 0.1
  window: 20
  raise_above: 0.6
  lower_below: 0.4
  success_image_sim: 0.889   # chosen at CPU scale: rerun recipes.reward_landscape with the paper-scale
                             #   encoder and take its "own success signal" threshold before a paper run
episodes: 10000
rounds_per_iteration: 1      # 20 episodes (200 transitions) per PPO update
eval:
  every_episodes: 500
  episodes: 100
  seed_start: 500000
output_dir: outputs/policy_paper/seed0
