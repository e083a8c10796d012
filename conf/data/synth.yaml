# The embedded default: scenes rendered once into data.cache_dir (keyed by every
# generator parameter below) and read back exactly like a YCB-Video root.
# Render the real YCB models instead of procedural ones:
#   data.models_root=../shared/ycb/models data.symmetries=../shared/ycb/symmetries.txt
defaults:
  - base
  - /scene@scene: default

_target_: symlit.synth.datamodule.SyntheticDataModule
scenes: 400                  # object layouts (split 80/10/10 by scene into train/val/test)
frames_per_scene: 4          # camera views of each layout
generator_seed: 0
models_root: null            # null: the procedural library
symmetries: null
classes: null
render_workers: 2
png_compression: 0           # colour and depth PNGs stored: 2.4 GB, decoded 3.7x faster than at level 1 (1.2 GB)
scene:
  visibility_tolerance: ${..visibility_tolerance}
