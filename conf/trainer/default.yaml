_target_: lightning.Trainer
accelerator: auto
devices: 1
max_epochs: 9               # 12.5 to 19 minutes on a 2-core AMX CPU in bf16, about 22 on a 2-core AVX2 one in float32, rendering included (docs/results.md)
val_check_interval: 1.0     # validate once an epoch (the stage switch falls back on a batch count)
precision: ${symlit.precision:}   # bf16-mixed where the hardware has bfloat16 (symlit.resolvers), else 32-true
log_every_n_steps: 20
deterministic: false
default_root_dir: ${hydra:runtime.output_dir}
plugins:                    # checkpoints written whole or not at all; the save before last.ckpt kept as last.prev.ckpt
  - _target_: symlit.checkpoints.SafeCheckpointIO
