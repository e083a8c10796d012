# The paper's size: ResNet-18-like PSP CNN, DenseFusion's PointNet widths, 1000 points.
defaults:
  - base

net:
  point_widths: [64, 128, 512, 1024]
  head_widths: [640, 256, 128]
  cnn:
    _target_: symlit.model.PSPEmbedding
    stem_channels: 64
    stage_channels: [64, 128, 256]
    blocks_per_stage: 2
    psp_channels: 256
    pool_sizes: [1, 2, 3, 6]
    embedding_dim: 32
