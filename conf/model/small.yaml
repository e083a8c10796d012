# The default: trains well on a 2-core CPU.
defaults:
  - base

optimizer:
  lr: 3.0e-3
scheduler:                   # linear warm-up, then cosine decay to 2 % over the whole run
  _target_: symlit.model.schedule.warmup_cosine
  _partial_: true
  warmup_steps: 30
  final_factor: 0.02
net:
  point_widths: [64, 64, 128, 256]
  head_widths: [128, 64]
  class_embedding: 16
  neighbours: 16
  cnn:
    _target_: symlit.model.PSPEmbedding
    stem_channels: 16
    stage_channels: [16, 32, 64]
    blocks_per_stage: 1
    psp_channels: 64
    pool_sizes: [1, 2, 4]
    embedding_dim: 32
