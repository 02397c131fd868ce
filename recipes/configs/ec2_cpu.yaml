# EC2 pre-training at CPU scale: the appendix's model shrunk so the game and the completion stage
# finish in minutes on 2 CPU cores (small ResNet on 64 px frames, a 2-layer width-128 GPT).
model:
  backbone: resnet_small
  image_size: 64
  frame_dim: 128
  video_frames: 20          # A.1
  max_tokens: 10            # A.1
  vocab_size: 64            # our choice (the appendix gives none)
  layers: 2                 # paper 8 (A.4)
  heads: 4                  # paper 16
  width: 128                # paper 512
  kept_frames: 10           # A.2
  history: 10               # A.3
game:
  steps: 300
  batch_size: 16
  lr: 0.001
completion:
  steps: 300
  batch_size: 32
  lr: 0.0001
prompt: emergent
output_dir: outputs/ec2_cpu
