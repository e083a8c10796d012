# Stage two starts when the validation on-plane AUROC is good and has stopped improving.
stage_switch:
  _target_: symlit.callbacks.StageSwitch
  mode: stable                # stable | epoch | step
  monitor: val/onplane_auroc
  higher_is_better: true
  min_value: 0.7
  min_delta: 0.01
  patience: 2
  # stable mode: switch after this many epochs at the latest (fractions allowed). The rule
  # needs patience + 1 checks (3 epochs at the default one check an epoch); the 9-epoch CPU
  # default does not wait that long, so its normals get more steps from switching at half
  # an epoch.
  max_epochs: 0.5
  switch_epoch: null          # epoch mode
  switch_step: null           # step mode
  start_stage: 1
  final_stage: 2
  strict: true                # stable mode: stop when the monitored metric was not logged
