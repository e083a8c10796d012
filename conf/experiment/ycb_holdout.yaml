# @package _global_
# experiment=ycb with four YCB classes never seen in training (a can, a box, the mug, the
# drill) and class-agnostic heads; evaluate as experiment=holdout says.
defaults:
  - ycb
task_name: ycb_holdout
data:
  holdout_classes: [005_tomato_soup_can, 008_pudding_box, 025_mug, 035_power_drill]
model:
  net:
    per_class_heads: false
    class_embedding: 0
