# Few-shot BC through EC2, R3M, BC-Z and UCMR at CPU scale: two MetaWorld tasks and pouring water,
# 64 px frames, 150-step MetaWorld episodes (paper 500), 2,000 BC steps (paper 20,000), 10
# evaluation rollouts per checkpoint (R3M: 50).
scale: cpu
tasks: [drawer-open-v3, button-press-topdown-v3, water]
demo_counts: [5, 10, 25]
instructions: [language, video]
representations: [ec2, r3m, bcz, ucmr]
seeds: 5
pretrain_demos: 10
horizon: 150
image_size: 64
ec2_config: recipes/configs/ec2_cpu.yaml
r3m_steps: 300
r3m_batch_size: 8
r3m_backbone: resnet_small
bcz_steps: 300               # BC-Z's gin: 50,000
bcz_videos_per_batch: 4
bcz_lr: 0.00025
bcz_backbone: resnet_small
ucmr_encoder_path: outputs/encoder_cpu_v2/encoder
bc_steps: 2000
batch_size: 32
lr: 0.001
eval_every: 2000           # CPU scale: one evaluation, at the end (best = final)
eval_episodes: 10
work: outputs/ec2_fewshot/cpu
runs_dir: results/ec2_cpu_runs      # finished BC runs, committed as they accumulate
# variants of the grid (their own ucmr-ec2 calls; the command is in each JSON), shown beside the table:
# EC²'s head on the current frame only: --ec2_history=1 --representations='[ec2]'
# --runs_dir=results/ec2_cpu_ablation_history1/runs --results_dir=results/ec2_cpu_ablation_history1
ablations: [results/ec2_cpu_ablation_history1/ec2_cpu.json]
