# A tiny rendered dataset for smoke runs (python -m symlit.train experiment=smoke;
# python -m symlit.evaluate data=smoke ckpt_path=...): 3 layouts x 2 views.
defaults:
  - synth

scenes: 3
frames_per_scene: 2
num_workers: 0
