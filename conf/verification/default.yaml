# Verification of candidate planes (symlit.verification.VerificationConfig).
evidence_points: 512         # points per object scored (a random subset of the sample's)
fit_points: 128              # of those, points mirrored in each symmetric-fitting step
neighbours: 12               # k of the normal estimate
fit_radii: [0.015, 0.01, 0.006]   # m: correspondence radius of each fitting step ([]: no refinement)
correspondence_angle: 30.0   # deg: a correspondence's normals must agree this well
normal_weight: 0.01          # m per unit of mirrored-normal residual
match_spacing: 2.0           # a mirrored point lands on the surface within 2 x point spacing ...
min_match_distance: 0.004    # m: ... and at least this
free_space_margin: 0.01      # m: a mirrored point this far in front of the measured depth contradicts
vote_distance: 0.004         # m: points this close to a plane are its votes
vote_angle: 20.0             # deg: a vote's predicted normal agrees this well
principal_planes: true       # the cloud's principal planes are candidates too
calibration:                 # confidence = sigmoid(bias + sum w_k feature_k): benchmarks/calibrate_verification.py
  bias: -4.0
  fit: 6.0
  violation: -12.0
  informative: 0.0
  onplane: 2.0
  support: 3.0
  ransac_score: 0.0
  is_ransac: 0.0
  is_proposal: 0.0
  is_principal: 0.0
merge_angle: 10.0            # deg and m: near-duplicates of a more confident plane are dropped
merge_distance: 0.01
orthogonal_tolerance: 10.0   # deg: kept planes are perpendicular within this
min_confidence: 0.001        # the lowest confidence of Table 1's grid
max_planes: 3
