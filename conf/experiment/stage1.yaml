# @package _global_
# Stage one only: the on-plane head.
task_name: stage1
callbacks:
  stage_switch:
    final_stage: 1
