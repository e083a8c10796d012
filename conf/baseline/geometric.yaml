# The geometric baseline after Ecins et al. (symlit.baselines.geometric.GeometricConfig;
# DESIGN.md section 4): python -m symlit.evaluate method=geometric
_target_: symlit.baselines.geometric.GeometricConfig
num_points: 1536             # points per object, a random subset of its pixels
normal_neighbours: 16        # k of the PCA normal estimate
pair_samples: 2000           # random point pairs proposing mirror planes
pair_normal_angle: 10.0      # deg: a pair's normals must mirror each other this well
min_pair_separation: 0.01    # m
pair_hypotheses: 12          # modes of the pair planes kept (plus the 3 principal planes)
cluster_angle: 6.0           # deg and m: the same plane when voting for modes
cluster_distance: 0.006
refine_points: 256           # reflected points per symmetric-fitting step
refine_iterations: 8         # Gauss-Newton steps
polish_iterations: 4         # steps with every point, for the planes kept
correspondence_start: 0.02   # m: correspondence radius, shrinking linearly ...
correspondence_end: 0.006    # m: ... to this one
correspondence_angle: 30.0   # deg: a correspondence's normals must agree this well
normal_weight: 0.01          # m per unit of mirrored-normal residual
match_spacing: 2.0           # a reflected point lands on the surface within 2 x point spacing ...
min_match_distance: 0.003    # m: ... and at least this
free_space_margin: 0.01      # m: a reflected point this far in front of the measured depth contradicts
violation_weight: 5.0        # confidence = fit share - 5 x contradicting share, clipped to [0, 1]
min_informative: 0.2         # planes moving fewer than 20 % of the points score 0
merge_angle: 10.0            # deg and m: near-duplicate detections are merged
merge_distance: 0.01
orthogonal_tolerance: 10.0   # deg: kept planes are mutually perpendicular within this (90: off)
max_planes: 3
axes:                        # the rotation axis (symlit.geometry.axis_search.AxisSearchConfig); null: planes only
  hypotheses: 16             # random subsets proposing the line that best meets their normal lines
  subset_points: 48
  refine_iterations: 3       # refits on the points whose normal lines pass within ...
  inlier_residual: 0.004     # m: ... this of the axis
  evidence_points: 256       # points rotated to score an axis
  rotation_steps: 7          # rotations by multiples of 360 / 7 deg are tested
  violation_weight: 5.0      # confidence = fit share - 5 x share rotated into seen free space, clipped to [0, 1]
  min_informative: 0.2       # axes moving fewer than 20 % of the points score 0
  line_residual: null        # no normal-line test (Ecins et al.'s score) ...
  line_sine: 0.5             # (of the points 30 deg or more from the axis; unused without the test)
