# Frames in the YCB-Video layout (the label image gives the instances, meta.mat the camera):
#   python -m symlit.predict frames=LIST data.root=DIR [ckpt_path=CKPT] [out=DIR]
# One plain RGB-D frame with an instance mask from any segmenter:
#   python -m symlit.predict color=PNG depth=PNG mask=PNG \
#       intrinsics=[fx,fy,cx,cy] depth_scale=S [class_ids=[c1,c2,...]]
# method=geometric (the baseline) needs no checkpoint. From Python: symlit.Detector.
defaults:
  - data: ycb
  - inference: default
  - baseline: geometric
  - _self_

method: network        # network (needs ckpt_path) | geometric (conf/baseline/geometric.yaml) | registration (the class models alone, no network)
ckpt_path: default     # default: the model shipped with symlit (docs/model_card.md), or a checkpoint of symlit.train
frames: null           # a frame list file (under data.root, or a path) or a list of frame ids
color: null            # or one plain frame: an 8-bit colour image,
depth: null            # its depth: 16-bit in depth_scale units per metre, or float metres (.tiff, .exr, .npy),
mask: null             # an instance mask (value k = instance k, 0 = background),
intrinsics: null       # [fx, fy, cx, cy] of both images, pixels,
depth_scale: null      # 16-bit depth units per metre (1000: millimetres),
class_ids: null        # [c1, c2, ...]: the class id of mask value k at position k; per-class models need them
out: null              # default: the run folder outputs/predict/runs/<time>
seed: 0
device: auto           # auto | cpu | cuda
progress: true         # a progress bar over the batches
precision: 32-true     # of the network's forward pass (Lightning's: 32-true, bf16-mixed, ...)
views: [image]         # image: overlay_<frame>.png per frame; 3d: also planes_<frame>_<k>.png per instance
overlay:
  min_confidence: 0.5  # planes below are drawn faint ...
  faint: true          # ... or, with false, left out
  band: 0.003          # m: the object's pixels this close to a plane draw its line
data:
  root: null           # the YCB-Video-layout root of frames=LIST; where it holds classes.txt, symmetries.txt
                       # and models/ (any frame form), the network's class templates come from them, as in evaluate
  augmentation: null

hydra:
  run:
    dir: outputs/predict/runs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
