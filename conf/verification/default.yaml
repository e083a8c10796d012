# Verification of candidate planes (symlit.verification.VerificationConfig).
_target_: symlit.verification.VerificationConfig
_convert_: all               # lists and mappings as Python's own
evidence_points: 600         # points per object the candidates are tested against (a random subset)
scored_points: 150           # of those, points mirrored to score each candidate
fit_points: 150              # of those, points mirrored in each symmetric-fitting step
neighbours: 12               # k of the normal estimate
fit_radii: [0.006]           # m: correspondence radius of each fitting step ([]: no refinement)
correspondence_angle: 30.0   # deg: a correspondence's normals must agree this well
normal_weight: 0.01          # m per unit of mirrored-normal residual
keep_unrefined: true         # score every candidate both as proposed and after fitting
match_spacing: 2.0           # a mirrored point lands on the surface within 2 x point spacing ...
min_match_distance: 0.004    # m: ... and at least this
free_space_margin: 0.01      # m: a mirrored point this far in front of the measured depth contradicts
vote_distance: 0.004         # m: points this close to a plane are its votes
vote_angle: 20.0             # deg: a vote's predicted normal agrees this well
principal_planes: false      # the cloud's principal planes as candidates too (with the class templates they add nothing)
pair_hypotheses: 6           # and this many modes of the mirror-pair planes (0: none) ...
pair_samples: 2000           # ... of this many random point pairs ...
pair_normal_angle: 10.0      # deg: ... whose normals mirror each other this well ...
min_pair_separation: 0.01    # m: ... at least this far apart
cluster_angle: 6.0           # deg and m: the same plane when voting for modes
cluster_distance: 0.006
surface_directions: 3        # the candidates also turned onto the nearest of this many most common surface-normal directions ...
snap_angle: 45.0             # deg: ... within this (a box's mirror planes lie parallel to its faces)
templates:                   # the class prior: the class's model registered to the view poses its planes (null: off)
  _target_: symlit.class_prior.TemplateConfig.from_settings
  points: 1000               # model points per class (drawn once; stored with the checkpoint; 300: real_val 0.965, renders 0.771 all-bin)
  observed_points: 300       # observed points registered (a random subset)
  icp: point_to_plane        # the ICP's steps (point_to_point: weighted Kabsch, 5 and 25 steps; real frames 0.871 all-bin against 0.965)
  starts: 64                 # start rotations, drawn uniformly once (seed start_seed) ...
  coarse_points: 100         # ... each registered on this many of the observed points ...
  coarse_iterations: 3       # ... in this many ICP steps ...
  refined_starts: 8          # ... after which the best this many ...
  iterations: 6              # ... take this many more ...
  poses: 2                   # ... and the best this many pose their planes
  trim: 3.0                  # ICP matches beyond trim x the median distance are outliers
  inlier_distance: 0.005     # m: an observed point this close to the posed model is explained
  violation_weight: 2.0      # poses ranked by inliers - violation_weight x seen-through share
  grid_cells: 24             # nearest model points looked up in a grid of 24^3 cells per class ...
  grid_neighbours: 8         # ... among the 8 nearest each cell's centre
  retry_below: null          # an object whose best pose ranks below this (e.g. 0.0) registers again (null: never), from ...
  shifts: 4                  # ... each start and each start moved 1 to 4 steps either way along the model's longest axis ...
  shift_step: 0.075          # ... of 0.075 x its longest side, keeping per start the move with the most coarse points ...
  shift_inlier_distance: 0.01  # ... this close (m) to the facing model; the better-ranked fit is kept
  alternatives:              # the poses a view may leave open (docs/method.md):
    turns: 8                 # the best pose turned about each principal axis of its model in 45-degree steps, registered again
    footprint: 8             # all ranked by the observed points within 5 mm of a model point's tangent plane and no farther from it
                             # than its 8th nearest model point (null: within 5 mm of a model point, the registration's own test)
  agreement_angle: 10.0      # deg: a candidate within this angle ...
  agreement_distance: 0.005  # ... and offset (m, at the object) of a posed model plane agrees with it (0.01: the renders'
                             # validation split 0.772 against 0.793 all-bin, real_val 0.987 against 1.000, docs/results.md)
  same_plane_distance: 0.01  # m: two poses within agreement_angle and this offset pose the same plane (the consensus below)
  consensus_margin: 0.05     # the refined and alternative poses ranked within this of the best explain the view as well: a posed
                             # plane's consensus (the share of them posing it too) scales its confidence (a hidden mug handle: low)
  colour_margin: 0.1         # of those poses, the ones whose planes no pose holds with model colours (the meshes', data.meshes_root,
                             # stored with the checkpoint) correlating with the view's within this of the best do not count; where
                             # that is the best pose, the best-ranked pose left takes its place (null: the shape alone) ...
  colour_contrast: 0.08      # ... unless the model's or the view's grey levels there spread less than this (a plain surface)
  start_seed: 0              # the real frames' all-bin PxR moves by about 0.05 with it (docs/results.md)
  whole_labels: true         # the registered classes' samples keep every labelled pixel whatever data.depth_gap the network
                             # was trained with (the shipped model on real_val: 1.000 all-bin against 0.987 cut, docs/results.md)
  free_space_margin: ${..free_space_margin}   # m: the verification's, for ranking the poses
axes:                        # the rotation axis of an object no class model poses one for, searched in the frame (null: none):
  _target_: symlit.geometry.axis_search.AxisSearchConfig
  hypotheses: 16             # random subsets proposing the line that best meets their normal lines
  subset_points: 48
  refine_iterations: 3       # refits on the points whose normal lines pass within ...
  inlier_residual: 0.004     # m: ... this of the axis
  evidence_points: 256       # points rotated to score an axis
  rotation_steps: 7          # rotations by multiples of 360 / 7 deg are tested
  violation_weight: 0.5      # confidence = fit share - 0.5 x share rotated into seen free space, clipped to [0, 1], ...
  min_informative: 0.2       # axes moving fewer than 20 % of the points score 0
  line_residual: 0.002       # m: the confidence times the share of the points whose normal lines pass this close to the axis,
  line_sine: 0.5             # of those whose normal is 30 deg or more from it (a surface of revolution: all; a box: a strip)
# confidence = sigmoid(bias + sum w_k feature_k), fitted on the validation split of
# experiment=ycb's renders for its checkpoint; for the objects a class model poses planes for:
#   python benchmarks/calibrate_verification.py --ckpt <experiment=ycb run>/checkpoints/best.ckpt \
#       data.models_root=../shared/ycb/models data.symmetries=../shared/ycb/symmetries.txt
calibration:
  bias: -3.767
  fit: 0.856
  violation: -1.349
  informative: 0.803
  onplane: 3.145
  support: 2.657
  ransac_score: 0.110
  template_inliers: -0.405
  template_violation: -0.066
  template_agreement: 2.315
  is_ransac: 0.029
  is_proposal: 0.447
  is_principal: -0.340
  is_pair: -0.421
  is_template: 0.285
  is_refined: -0.123
# ... and for every other object (no class model: the network's votes and the frame decide),
# fitted on their candidates alone, the same command with inference.verification.templates=null
# (the network alone on the renders' validation split 0.616 against 0.600 with the weights above),
# its bias (fitted: -3.308) then lowered until the planes of confidence >= 0.5 there are right
# 9 times in 10 (0.912; -4.5: 0.899), which moves no plane's rank: python -m symlit.evaluate
# split=validate [the renders' overrides] inference.verification.templates=null
calibration_without_model:
  bias: -4.6
  fit: 0.852
  violation: -1.928
  informative: 0.154
  onplane: 4.928
  support: 3.149
  ransac_score: 0.598
  template_inliers: 0.000
  template_violation: 0.000
  template_agreement: 0.000
  is_ransac: 0.324
  is_proposal: 0.316
  is_principal: 0.000
  is_pair: -0.640
  is_template: 0.000
  is_refined: 0.016
merge_angle: 10.0            # deg and m: near-duplicates of a more confident plane are dropped
merge_distance: 0.01
orthogonal_tolerance: 10.0   # deg: kept planes are perpendicular within this
min_confidence: 0.001        # the lowest confidence of Table 1's grid
class_prior: true            # at most as many planes as the class has in the training annotation
max_planes: 3
