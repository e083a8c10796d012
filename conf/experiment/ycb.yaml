# @package _global_
# Train on renders of the shared YCB-Video models for real YCB-Video frames
# (python -m symlit.train experiment=ycb); best.ckpt by the verified planes' validation AP
# at 1 cm. Measure on the real frames with
#   python -m symlit.evaluate ckpt_path=RUN/checkpoints/best.ckpt data=ycb \
#       data.root=../shared/ycb data.test_list=image_sets/real_val.txt
# The default sensor and flat class colours did better on the real frames than the
# YCB-Video sensor preset (scene@data.scene=ycb_video), and one head shared by the classes
# better than the paper's per-class heads (the heavily occluded bin 0.62 against 0.17),
# docs/results.md.
task_name: ycb
data:
  models_root: ${oc.env:SYMLIT_YCB_ROOT,../shared/ycb}/models
  symmetries: ${oc.env:SYMLIT_YCB_ROOT,../shared/ycb}/symmetries.txt
model:
  net:
    per_class_heads: false   # class-agnostic heads (the class prior stays in the verification)
trainer:
  max_epochs: 14             # 39 to 47 min from an empty cache on the 2-core AVX2 CPU; 22 epochs did no better on the real frames (docs/results.md)
callbacks:
  model_checkpoint:
    monitor: val_planes/all/ap@0.01
