# From the axis head's point-wise votes to at most one rotation axis per object
# (symlit.axis_fusion.AxisFusionConfig; networks with model.axes=true).
_target_: symlit.axis_fusion.AxisFusionConfig
min_presence: 0.5            # objects with a lower mean axis probability get no axis
hypotheses: 32               # votes tried as the mode of the votes
vote_angle: 15.0             # deg: votes whose direction lies within this of the fused axis ...
vote_distance: 0.01          # m: ... and whose foot within this of it keep voting
iterations: 3                # refits on the agreeing votes
refine_residual: 0.004       # m: refit on the observed normal lines passing this near (null: votes alone)
normal_neighbours: 16        # k of the PCA normals of that refit
