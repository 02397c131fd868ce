# Simulated datasets at the paper's scale (§4.1.4), one LeRobot dataset per task under
# outputs/datasets/paper/<task>. Resumable: rerun the same command after any interruption.
#   python -m data_tools.collect --config_path recipes/configs/data_paper.yaml
tasks: [water, quantitative, sand]
root: outputs/datasets/paper
demos: null                # the paper's counts: water 100, quantitative 30, sand 100 (§4.1.4)
success_fraction: 0.5      # "50 ... task success demonstrations and 50 ... task failure demonstrations"
failure_outcomes: [spill, overpour]
quantitative_fractions: [0.1, 0.5, 1.0]   # §4.4 target volumes, cycled over the demonstrations
explore_episodes: 20       # 20 episodes x 50 frames = the paper's "1,000 images of a robot holding a
explore_steps: 50          #   cup in random motion"
aux_episodes: 10           # empty-handed waving per performer (the paper gives no count): 500 images each
aux_steps: 50
image_size: 244            # encoder_paper.yaml: inputs "resized to 244 x 244 pixels" (§4.1.1)
sample_rate: 48000
video: true
flush_every: 20
seed: 0
