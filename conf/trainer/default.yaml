_target_: lightning.Trainer
accelerator: auto
devices: 1
max_epochs: 3               # the default run fits in 15 minutes on a 2-core CPU, rendering included
val_check_interval: 0.5     # validate twice an epoch: more checks for the stage switch
precision: 32
log_every_n_steps: 20
deterministic: false
default_root_dir: ${hydra:runtime.output_dir}
