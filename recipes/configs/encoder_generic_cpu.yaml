# The offline stand-in for "pretrained ResNet50" (paper Table II) at CPU scale: the UCMR encoder's
# architecture (encoder_cpu.yaml) on the same frames, trained on a generic self-supervised objective
# only - SimSiam (ConLoss) on the raw, unmixed frames; no Task-Performer Mixup, no audio labels - for
# the 30 epochs the UCMR encoder gets in all (10 ConLoss + 20 CroMLoss). ImageNet weights cannot be
# fetched here; recipes/configs/encoder_generic_paper.yaml says how to use a local file instead.
#   python recipes/train_encoder.py --config_path recipes/configs/encoder_generic_cpu.yaml \
#       --dataset.root outputs/datasets/cpu/water --output_dir outputs/encoder_generic_cpu
model:
  backbone: resnet_small
  image_size: 64
  feature_dim: 512
  proj_dim: 512
  pred_dim: 128
con:
  epochs: 30
  batch_size: 64
crom:
  epochs: 0                  # no audio labels
  batch_size: 32
lr: 0.0002
lr_schedule: cosine
mixup:
  mode: none                 # the raw frames
holdout:
  fraction: 0.2
eval_every: 0
output_dir: outputs/encoder_generic_cpu
