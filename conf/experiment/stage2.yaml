# @package _global_
# The full two-stage schedule. From a stage-one checkpoint instead:
#   experiment=stage2 init_from=PATH/best.ckpt callbacks.stage_switch.start_stage=2
task_name: stage2
