# python -m symlit.train [experiment=stage1|stage2] [data=synth|ycb] [key=value ...]
defaults:
  - _self_              # first, so that an experiment can override the values below
  - data: synth
  - model: small
  - trainer: default
  - callbacks: default
  - logger: tensorboard
  - bins: paper
  - inference: default
  - metric: symmetry_pr
  - experiment: null

seed: 0
task_name: train
ckpt_path: null        # resume a run from this checkpoint (optimizer, stage and all)
init_from: null        # start from these weights only (e.g. a stage-one checkpoint)

hydra:
  run:
    dir: outputs/${task_name}/runs/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/${task_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
