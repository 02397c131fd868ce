# "Pretrained ResNet50" of paper Table II at the paper's scale. Two routes, and every table says which:
#  * ImageNet (the paper's): a local torchvision file, no training -
#      python recipes/train_encoder.py --config_path recipes/configs/encoder_generic_paper.yaml \
#          --model.pretrained_path=weights/resnet50-11ad3fa6.pth --con.epochs=0 --dataset.root ...
#    (the 512-d head on top of the pooled 2048-d features stays at its random initialisation).
#  * offline stand-in (no weights file, as here): the same ResNet50 trained on a generic
#    self-supervised objective only - SimSiam (ConLoss) on the raw, unmixed frames, no Task-Performer
#    Mixup, no audio labels - for the 100 ConLoss epochs of encoder_paper.yaml.
model:
  backbone: resnet50
  image_size: 244
  feature_dim: 512
  proj_dim: 2048
  pred_dim: 512
  pretrained_path: null
con:
  epochs: 100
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
output_dir: outputs/encoder_generic_paper
