# From the network's outputs to planes (symlit.network_planes.InferenceConfig): the RANSAC's
# planes, the network's proposals and the cloud's principal planes, each refined on the
# observed points and scored by the frame's evidence. inference=paper: the paper's fusion.
defaults:
  - /ransac@ransac: paper
  - /axis_fusion@axes: default
  - /verification@verification: default
  - _self_

_target_: symlit.network_planes.InferenceConfig
