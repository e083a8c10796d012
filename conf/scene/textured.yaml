# Scenes of textured meshes like YCB-Video's (experiment=ycb): the camera's distance and
# elevation about those of the shared real frames (0.80 to 1.06 m, 35 to 39 degrees,
# python benchmarks/camera_poses.py) widened for other videos, and the real sensor's
# whole-millimetre depth with little noise on smooth surfaces (python benchmarks/sensor_gap.py);
# the projector's shadows stay off (projector_baseline, conf/scene/default.yaml: they cost
# the network alone on the real frames, docs/results.md).
defaults:
  - default

distance: [0.6, 1.3]         # m
elevation_deg: [20.0, 60.0]
depth_noise: 0.0002          # m at 1 m depth
depth_quantum: 0.001         # m
