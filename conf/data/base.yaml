# Reader settings shared by every dataset config (included through `defaults`; not a
# dataset by itself). Values fixed by the evaluation protocol (DESIGN.md sections 1, 4).
_target_: symlit.data.SymmetryDataModule
meshes_root: null            # <class>/textured.obj of the classes: the class templates' colours (verification.templates.colour_margin);
                             # data=synth renders the real models (models_root) as these textured meshes
num_points: 1000             # N points per sample (the paper's)
min_valid_pixels: 50         # instances with fewer labelled pixels with depth are skipped
visibility_tolerance: 0.01   # m: a posed model point is visible if the depth agrees this well
circumference_band: 0.004    # m: model points this close to a plane make up its cut
depth_window: 64             # pixels: depth around each instance, for verifying planes against free space
depth_window_scale: 2.5      # the window spans 2.5 x the instance's box side
crop_size: 64                # int: crops resized to this square (fast on a CPU); null: DenseFusion's crops, padded per batch
depth_gap: null              # m: drop an instance's pixels cut off from its bulk by a larger depth jump (labels bleeding onto
                             # the background; experiment=ycb: 0.01); stored in the checkpoint, and evaluate and predict cut the same
                             # way except for the classes whose model they register (verification.templates.whole_labels)
batch_size: 16
num_workers: 2
seed: ${oc.select:seed,0}    # the run's seed when there is one
skip_bad_frames: true        # log and skip unreadable frames instead of stopping the run
prepare_instances: true      # cut the fixed part of each training and validation instance once (into cache_dir)
cache_dir: ${oc.env:SYMLIT_CACHE_DIR,'~/.cache/symlit'}   # index (and rendered data) cache
holdout_classes: null        # classes (names or ids) left out of training and validation (experiment=holdout)
test_classes: all            # the test split's classes: all | seen | holdout (symlit.evaluate split=seen|holdout sets it)
augmentation:                # training split only
  _target_: symlit.data.augment.Augmentation
  brightness: 0.2
  contrast: 0.2
  saturation: 0.2
  hue: 0.05
  depth_noise: 0.001         # m, Gaussian, per point
  translation_noise: 0.03    # m, uniform per axis, whole cloud (DenseFusion's)
