# UCMR encoder at the paper's scale (§4.1.1): ResNet50 backbone, 244 x 244 inputs, ConLoss 100 epochs
# at batch 64, then CroMLoss 400 epochs at batch 32, Adam lr 2e-4. Needs a GPU.
#   accelerate launch recipes/train_encoder.py --config_path recipes/configs/encoder_paper.yaml --dataset.root ...
model:
  backbone: resnet50
  image_size: 244            # §4.1.1 "resized to 244 x 244 pixels"
  feature_dim: 512           # §4.1.2 the policy takes a 512-d feature
  proj_dim: 2048             # SimSiam defaults
  pred_dim: 512
  pretrained_path: null      # optional local torchvision ImageNet file, e.g. weights/resnet50-11ad3fa6.pth
con:
  epochs: 100                # §4.1.1
  batch_size: 64
crom:
  epochs: 400                # §4.1.1
  batch_size: 32
lr: 0.0002                   # §4.1.1 Adam
lr_schedule: cosine         # per stage, to 0; the paper gives only the initial rate
mixup:
  mode: blend
  task_weight_min: 0.5
  task_weight_max: 0.7
holdout:
  fraction: 0.2              # whole episodes per performer, stratified by audio class
eval_every: 20
output_dir: outputs/encoder_paper
