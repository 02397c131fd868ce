# EC2 pre-training at the appendix's scale (use a GPU): ResNet-50 frames, an 8-layer, 16-head,
# width-512 GPT (A.4: 25.81 M parameters), 20-frame videos, messages of up to 10 tokens.
model:
  backbone: resnet50
  image_size: 224
  frame_dim: 512
  video_frames: 20
  max_tokens: 10
  vocab_size: 64
  layers: 8
  heads: 16
  width: 512
  kept_frames: 10
  history: 10
game:
  steps: 20000
  batch_size: 64
  lr: 0.001
completion:
  steps: 20000
  batch_size: 64
  lr: 0.0001
prompt: emergent
output_dir: outputs/ec2_paper
