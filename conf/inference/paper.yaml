# The paper's fusion: the three-step RANSAC with the authors' constants, its planes and
# confidences as they are (symlit.network_planes.InferenceConfig). inference=paper
defaults:
  - /ransac@ransac: paper
  - /axis_fusion@axes: default
  - _self_

_target_: symlit.network_planes.InferenceConfig

verification: null
