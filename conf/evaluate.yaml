# python -m symlit.evaluate ckpt_path=CKPT [data=ycb data.root=DIR] [out=DIR]
# python -m symlit.evaluate predictions=FILE data=ycb data.root=DIR [out=DIR]
defaults:
  - data: synth
  - bins: paper
  - inference: ransac
  - metric: symmetry_pr
  - _self_

method: network        # network (needs ckpt_path) | geometric (issue 6)
ckpt_path: null
predictions: null      # score this predictions.jsonl instead of running a model
split: test            # test | validate
out: null              # default: the run folder outputs/evaluate/runs/<time>
seed: 0
device: auto           # auto | cpu | cuda
data:
  num_workers: 2
  augmentation: null

hydra:
  run:
    dir: outputs/evaluate/runs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
