# python -m symlit.data.inspect root=DIR frames=LISTFILE  -> JSON list on stdout
defaults:
  - data: ycb
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled
  - _self_

root: ???      # dataset root in the YCB-Video layout
frames: ???    # frame list, a path or relative to root
data:
  root: ${root}
indent: 2

hydra:
  run:
    dir: .
  output_subdir: null
