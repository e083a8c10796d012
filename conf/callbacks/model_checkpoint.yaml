# last.ckpt and the best by val/quality = on-plane AUROC x (1 - median normal error / 90 deg)
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${hydra:runtime.output_dir}/checkpoints
  filename: best
  monitor: val/quality
  mode: max
  save_last: true
  save_top_k: 1
  auto_insert_metric_name: false
