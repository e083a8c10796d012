_target_: lightning.Trainer
accelerator: auto
devices: 1
max_epochs: 20
precision: 32
log_every_n_steps: 20
deterministic: false
default_root_dir: ${hydra:runtime.output_dir}
