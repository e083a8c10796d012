# python -m symlit.synth out=DIR scenes=N frames_per_scene=K seed=S [models_root=DIR symmetries=FILE]
defaults:
  - data@reader: base        # the reader's settings (visibility tolerance)
  - scene: default
  - override hydra/job_logging: disabled   # no log file beside the dataset
  - _self_

out: ???                     # dataset root to write (YCB-Video layout)
scenes: 10                   # object layouts
frames_per_scene: 5          # camera views of each layout
seed: 0
models_root: null            # render these models (<class>/points.xyz) instead of procedural ones
symmetries: null             # their symmetries.txt (needed with models_root)
meshes_root: null            # render the models from these textured meshes (<class>/textured.obj)
classes: null                # their classes.txt (default: beside models_root, else folder names)
workers: 2                   # rendering processes (the output does not depend on it)
png_compression: 1           # zlib level of colour and depth PNGs (0: twice the size, 3.7x faster to decode)
scene:
  visibility_tolerance: ${reader.visibility_tolerance}

hydra:
  run:
    dir: .
  output_subdir: null
