# Simulated datasets at CPU scale: the three tasks of the paper, each its own LeRobot dataset under
# outputs/datasets/cpu/<task>, in a few minutes on 2 CPU cores. Counts are scaled down; the schema,
# the 20 Hz frames with 50 ms audio windows and the 50/50 success/failure split are the paper's.
#   python -m data_tools.collect --config_path recipes/configs/data_cpu.yaml
#   python -m data_tools.labeler_robustness   # held-out labeler accuracy (audio only) -> results/labeler_robustness.json
tasks: [water, quantitative, sand]
root: outputs/datasets/cpu
demos: 20                  # paper: water 100, quantitative 30, sand 100
success_fraction: 0.5      # §4.1.4: half successful, half failed
failure_outcomes: [spill, overpour]
explore_episodes: 40       # robot random exploration holding the container: 2,000 frames, what held-out
                           #   robot frames need to reach ~95 % (24 episodes: 82.5 %; the paper used 1,000)
explore_steps: 50
aux_episodes: 2            # empty-handed waving, per performer (auxiliary mixup images)
aux_steps: 50
image_size: 64             # encoder_cpu.yaml trains on 64 x 64
sample_rate: 48000
video: true
flush_every: 10
scene: none               # scene variation preset (none | train | test: ucmr_policy/envs/variation.py)
seed: 0
