# python -m symlit.evaluate [ckpt_path=CKPT] [data=ycb data.root=DIR] [out=DIR]
# python -m symlit.evaluate method=geometric [data=ycb data.root=DIR] [out=DIR]
# python -m symlit.evaluate predictions=FILE data=ycb data.root=DIR [out=DIR]
defaults:
  - data: synth
  - bins: paper
  - inference: default
  - metric: symmetry_pr
  - baseline: geometric
  - _self_

method: network        # network (needs ckpt_path) | geometric (conf/baseline/geometric.yaml) | registration (the class models alone, no network)
ckpt_path: default     # default: the model shipped with symlit (docs/model_card.md), or a checkpoint of symlit.train
predictions: null      # score this predictions.jsonl instead of running a model
split: test            # test | validate | seen | holdout (the test frames' instances of the classes kept / left out by data.holdout_classes)
out: null              # default: the run folder outputs/evaluate/runs/<time>
seed: 0
per_class: false       # also Table 1 per class and bin, the median angle error and the confident planes' precision (metrics.json per_class)
confident: 0.5         # the precision of the planes at least this confident (1 - how often a confident plane is wrong), per bin and class
figures: 6             # planes_<k>.png: points with predicted and GT planes of this many instances
metrics: [fscore, errors, symmetrynet, shrec, sde, axis_planes, axes]   # sections of metrics.json beside Table 1 (always there; axes: where the method detects them)
symmetrynet:           # SymmetryNet's protocol (symlit.plane_errors.ReflectionPR), metrics.json "symmetrynet"
  error_angle: 15.0    # deg: a plane matches when its dense reflective error <= tan(error_angle)
shrec:                 # SHREC 2023 / Symmetria MAP and PHC (symlit.plane_errors.ShrecScores), metrics.json "shrec"
  theta: 0.0603        # normals match when 1 - |n . n_gt| <= theta (0.0603: 20 deg, Table 1's angle)
  epsilon: 0.05        # offsets within epsilon x the object's bounding-box diagonal (about 1 cm at 20 cm)
sde:                   # symmetry distance error on the posed class model (symlit.plane_errors.SymmetryDistance), metrics.json "sde"
  model_points: 500    # model points per class, mirrored and matched
device: auto           # auto | cpu | cuda
precision: 32-true     # of the network's forward pass (Lightning's: 32-true, bf16-mixed, ...)
data:
  num_workers: 2
  augmentation: null

hydra:
  run:
    dir: outputs/evaluate/runs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false

# The paper's Table 1 (YCB-Video test set, d_th = 1 cm, 20 deg), printed beside ours.
paper_table1:
  occ_lt60: {precision: 0.91, recall: 0.38, pxr: 0.346}
  occ_60_80: {precision: 0.80, recall: 0.32, pxr: 0.256}
  occ_ge80: {precision: 0.86, recall: 0.60, pxr: 0.516}
