# Few-shot BC at the appendix's scale (use a GPU): ResNet-50 representations, 500-step MetaWorld
# episodes, 20,000 BC steps evaluated every 1,000 on 50 rollouts (R3M's protocol).
scale: paper
tasks: [drawer-open-v3, button-press-topdown-v3, hammer-v3, assembly-v3, bin-picking-v3, water]
demo_counts: [5, 10, 25]
instructions: [language, video]
representations: [ec2, r3m, bcz, ucmr]
seeds: 5
pretrain_demos: 100
horizon: 500
image_size: 224
ec2_config: recipes/configs/ec2_paper.yaml
r3m_steps: 100000
r3m_batch_size: 16
r3m_backbone: resnet50
bcz_steps: 50000
bcz_videos_per_batch: 4
bcz_lr: 0.00025
bcz_backbone: resnet18
ucmr_encoder_path: outputs/encoder_paper/encoder
bc_steps: 20000
batch_size: 32
lr: 0.001
eval_every: 1000
eval_episodes: 50
work: outputs/ec2_fewshot/paper
runs_dir: results/ec2_paper_runs      # finished BC runs, committed as they accumulate
