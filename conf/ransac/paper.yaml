# Three-step RANSAC fusion with the paper's constants (symlit.inference.RansacConfig; DESIGN.md section 4).
_target_: symlit.inference.RansacConfig
confidence_floor: 0.5        # candidate points: P > max(floor, mix * max P + (1 - mix) * mean P)
confidence_mix: 0.5
hypotheses: 10               # random proposals per round
inlier_distance: 0.002       # m: support and coverage
loose_distance: 0.003        # m: tie-break support
vote_distance: 0.6           # dist1: L1 between normals (sign-free) to vote for a proposal
removal_distance: 1.3        # dist2: L1 to the found plane's normal to be removed
deviation_penalty: 4.5       # confidence = covered share of Vote(C) - 4.5 x mean |component difference| of its normals (L1 / 3)
min_points: 20               # stop below this many candidate points
min_votes: 10                # drop a plane with fewer votes (symlit's addition)
max_planes: 3
refine_iterations: 3         # step 3's iterative optimiser, which the paper leaves open (symlit's): closed-form refits on the votes ...
refine_distance: 0.004       # m: ... this near the plane ...
normal_scale: 0.01           # m: ... and the weight of their predicted normals in it, above refine_distance / sqrt(3): a band of
                             # votes across a flat face spreads that much along the plane's normal (at 2 mm the refit turned to the
                             # face's normal: the paper's fusion 0.201 on real_val against 0.593, docs/results.md)
