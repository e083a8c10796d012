# @package _global_
# Objects never seen in training: one procedural class of each kind (a box, a can, a mug,
# a bracket) left out of training and validation, class-agnostic heads (one shared head,
# no class embedding). Then
#   python -m symlit.evaluate ckpt_path=RUN/checkpoints/best.ckpt split=seen|holdout
# scores the test frames' instances of the classes trained on / left out (the checkpoint
# names them).
task_name: holdout
data:
  holdout_classes: [box_pudding, can_tuna, mug_tall, ell_bracket]
model:
  net:
    per_class_heads: false
    class_embedding: 0
