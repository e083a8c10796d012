defaults:
  - stage_switch
  - model_checkpoint
  - progress
  - _self_
