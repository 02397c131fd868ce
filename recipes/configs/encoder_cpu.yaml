# UCMR encoder at CPU scale: a narrow ResNet-10 on 64 x 64 frames so one run (both stages) finishes
# in minutes on 2 CPU cores. Loss, optimiser, mixup and augmentations are the paper's; only the
# backbone, the image size, the head widths and the epoch counts are scaled down.
#   python recipes/train_encoder.py --config_path recipes/configs/encoder_cpu.yaml --dataset.synthetic=true
model:
  backbone: resnet_small
  image_size: 64
  feature_dim: 512           # same 512-d representation as the paper
  proj_dim: 512
  pred_dim: 128
con:
  epochs: 10                 # paper 100 (§4.1.1); the ConLoss converges in a few epochs at this size
  batch_size: 64             # §4.1.1
crom:
  epochs: 20                 # paper 400 (§4.1.1)
  batch_size: 32             # §4.1.1
lr: 0.0002                   # §4.1.1 Adam
lr_schedule: cosine         # per stage, to 0; the paper gives only the initial rate
mixup:
  mode: blend
  task_weight_min: 0.5
  task_weight_max: 0.7
holdout:
  fraction: 0.2              # whole episodes per performer, stratified by audio class
eval_every: 5
output_dir: outputs/encoder_cpu
