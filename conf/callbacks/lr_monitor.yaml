# The learning rate in TensorBoard (lr-Adam), every step.
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
