"""The model shipped with symlit: ``ycb.ckpt``, ``experiment=ycb`` trained on textured
renders of the YCB-Video models (docs/model_card.md). ``ckpt_path=default`` loads it."""
