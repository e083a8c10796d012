# @package _global_
# Train on renders of the shared YCB-Video objects' textured meshes for real YCB-Video
# frames (python -m symlit.train experiment=ycb): ray-cast depth and labels, texture-mapped
# colour under random lights on textured tables (scene=textured); best.ckpt by
# val/quality (the network's own on-plane AUROC and normal error: the verified planes'
# validation AP chose networks that were worse alone on the real frames,
# docs/results.md). Measure on the real frames with
#   python -m symlit.evaluate ckpt_path=RUN/checkpoints/best.ckpt data=ycb \
#       data.root=../shared/ycb data.test_list=image_sets/real_val.txt
# One head shared by the classes did better on the real frames than the paper's per-class
# heads (docs/results.md). The samples keep the pixels within 1 cm of their bulk's depth
# (data.depth_gap), except those of the classes whose model the verified default registers.
defaults:
  - override /scene@data.scene: textured
task_name: ycb
data:
  models_root: ${oc.env:SYMLIT_YCB_ROOT,../shared/ycb}/models
  symmetries: ${oc.env:SYMLIT_YCB_ROOT,../shared/ycb}/symmetries.txt
  meshes_root: ${oc.env:SYMLIT_YCB_ROOT,../shared/ycb}/meshes
  depth_gap: 0.01            # m: trained on the labels' bulk, cut as real frames are where no class model registers (their
                             # labels bleed onto the background); real_val, network alone: 0.565, trained on whole labels 0.384
model:
  net:
    per_class_heads: false   # class-agnostic heads (the class prior stays in the verification)
trainer:
  max_epochs: 14             # 19 to 23 min from an empty cache on the 2-core AVX512-BF16 CPU (docs/results.md)
