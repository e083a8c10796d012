# python -m symlit.synth twin root=DIR frames=LIST out=DIR [meshes_root=DIR] [seed=S]
# Digital twins of real frames (symlit.synth.twin): every frame of the list rendered
# anew from its meta.mat with the textured meshes, the sensor model of scene=textured.
defaults:
  - data@reader: base        # the reader's settings (visibility tolerance)
  - scene: textured
  - override hydra/job_logging: disabled
  - _self_

root: ???                    # a dataset root in the YCB-Video layout
frames: ???                  # its frame list (relative to root, or a path)
out: ???                     # the twins' root to write (YCB-Video layout)
models_root: ${root}/models
symmetries: ${root}/symmetries.txt
classes: ${root}/classes.txt
meshes_root: ${root}/meshes  # <class>/textured.obj, in the models' frame
seed: 0
scene:
  visibility_tolerance: ${reader.visibility_tolerance}
  label_translation: 0.0     # the real labels are drawn from the same poses: exact masks
  label_rotation_deg: 0.0

hydra:
  run:
    dir: .
  output_subdir: null
