# Stage two starts when the validation on-plane AUROC is good and has stopped improving.
stage_switch:
  _target_: symlit.callbacks.StageSwitch
  mode: stable                # stable | epoch | step
  monitor: val/onplane_auroc
  higher_is_better: true
  min_value: 0.7
  min_delta: 0.01
  patience: 2
  max_epochs: 1               # stable mode: switch at the start of this epoch at the latest
  switch_epoch: null          # epoch mode
  switch_step: null           # step mode
  start_stage: 1
  final_stage: 2
