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
refine_iterations: 3         # closed-form refits on the points near the plane
refine_distance: 0.006       # m: points used by a refit
normal_scale: 0.002          # m: weight of the predicted normals in the refit
proposal_gate: null          # m: each point's P times exp(-d^2 / 2 gate^2), d to the nearest of the network's plane proposals (symlit's; null: the paper's)
