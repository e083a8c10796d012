# python -m symlit.data.stats [data=synth|ycb data.root=DIR]: instances per bin and split
defaults:
  - data: synth
  - bins: paper
  - override hydra/job_logging: disabled
  - _self_

splits: [fit, validate, test]

hydra:
  run:
    dir: .
  output_subdir: null
