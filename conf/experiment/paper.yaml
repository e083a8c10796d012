# @package _global_
# The paper's setting: the DenseFusion-size network on DenseFusion crops, 1000 points,
# Adam at 1e-4 (meant for a GPU: python -m symlit.train experiment=paper).
defaults:
  - override /model: densefusion

task_name: paper
data:
  crop_size: null
  num_points: 1000
  batch_size: 8
trainer:
  max_epochs: 50
callbacks:
  stage_switch:
    max_epochs: 10           # room for the stability rule (the CPU default's 0.5 is a time budget)
