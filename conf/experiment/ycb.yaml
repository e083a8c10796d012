# @package _global_
# Train on renders of the shared YCB-Video models for real YCB-Video frames
# (python -m symlit.train experiment=ycb); best.ckpt by the verified planes' validation AP
# at 1 cm. Measure on the real frames with
#   python -m symlit.evaluate ckpt_path=RUN/checkpoints/best.ckpt data=ycb \
#       data.root=../shared/ycb data.test_list=image_sets/real_val.txt
# The default sensor and flat class colours did better on the real frames than the
# YCB-Video sensor preset (scene@data.scene=ycb_video), docs/results.md.
task_name: ycb
data:
  models_root: ${oc.env:SYMLIT_YCB_ROOT,../shared/ycb}/models
  symmetries: ${oc.env:SYMLIT_YCB_ROOT,../shared/ycb}/symmetries.txt
trainer:
  max_epochs: 14             # about 35 minutes from an empty cache on a 2-core CPU (limit 45)
callbacks:
  model_checkpoint:
    monitor: val_planes/all/ap@0.01
