# YCB-Video's sensor and objects as the shared real frames show them
# (python benchmarks/sensor_gap.py; docs/results.md): depth smoothed along surfaces and
# reported in whole millimetres, textured objects whose colours say nothing about their class.
defaults:
  - default

depth_smoothing: 2.0         # px
depth_noise: 0.00015         # m at 1 m depth
depth_quantum: 0.001         # m
random_colors: true
texture_amplitude: 110.0     # 8-bit levels
