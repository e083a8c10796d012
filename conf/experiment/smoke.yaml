# @package _global_
# A one-minute run that touches every part: renders 6 frames, trains on their one batch,
# validates once (python -m symlit.train experiment=smoke).
defaults:
  - override /data: smoke

task_name: smoke
trainer:
  max_epochs: 1
  limit_train_batches: 2
  limit_val_batches: 1
