defaults:
  - stage_switch
  - model_checkpoint
  - progress
  - lr_monitor
  - _self_
