# best.ckpt by val/quality = on-plane AUROC x (1 - median normal error / 90 deg), and
# last.ckpt, the latest state (rewritten at every validation: what a resumed run needs;
# ModelCheckpoint's own save_last only copies a checkpoint when the best one improves).
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${hydra:runtime.output_dir}/checkpoints
  filename: best
  monitor: val/quality
  mode: max
  save_top_k: 1
  auto_insert_metric_name: false
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${hydra:runtime.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  enable_version_counter: false
# last.ckpt also every so many training steps, so that a killed run loses at most these
# (a resume inside an epoch sees the batches it would have seen: symlit.data.sampler).
# A callback of its own: a step save must not stand in for the validation's save.
step_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${hydra:runtime.output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  every_n_train_steps: 100
  enable_version_counter: false
