# The training system (symlit.model.SymmetryModule); loss values of the paper's authors'
# code (DESIGN.md section 3). Network sizes come from model/small.yaml or densefusion.yaml.
_target_: symlit.model.SymmetryModule
eps1: 0.002                  # m: on-plane label distance
eps2: 0.003                  # m: normal-loss distance
confidence_threshold: 0.6    # P_th: the normal loss trains points with P(p) > P_th
normal_weight: 10.0          # lambda
pos_weight: null             # BCE weight of on-plane points; null balances each batch
focal_gamma: 0.0             # the on-plane loss scaled by (1 - p_t)^gamma (focal; symlit's; 0: the paper's cross-entropy)
slab_weight: 0.0             # weight of L_sl, the fusion's step 1 as a loss (symlit's; 0: the paper's losses)
slab_bandwidth: ${inference.ransac.inlier_distance}  # m: L_sl's slab width, the fusion's support distance
slab_separation: 0.01        # m: L_sl's slabs farther than this from a GT plane are rival planes (Table 1's d_th)
slab_vote_distance: ${inference.ransac.vote_distance}  # L_sl's normals' agreement scale, the fusion's dist1
proposal_weight: 0.2         # weight of the plane proposals' set loss L_pl (symlit's; needs net.plane_proposals)
proposal_offset_scale: 0.01  # m: plane offset error that costs as much as an L1 normal error of 1
compile_network: false       # torch.compile the network (inductor) when fitting starts: 0.9x eager on the 2-core AVX2 CPU after 111 s of compiling
axes: false                  # the rotation-axis head and its loss L_ax (symlit's; net.axes follows)
axis_weight: 1.0             # weight of L_ax
axis_offset_scale: 0.01      # m: foot-offset error that costs as much as an L1 direction error of 1
pr_batches: 8                # validation batches whose planes are detected and scored each validation (null: all)
image_log_points: 1000       # points of the cloud drawn to TensorBoard each validation
optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-4
scheduler: null
net:
  _target_: symlit.model.SymmetryNet
  num_classes: 21            # at least the dataset's number of classes
  per_class_heads: true      # the paper's; false shares one head between classes
  class_embedding: 0
  neighbours: 0
  use_color: true
  principal_axes: true       # points and normals in the cloud's principal frame (symlit's; false: the paper's)
  length_unit: 0.003         # m per unit of the coordinate inputs, about eps1 (symlit's; 1.0: the paper's metres)
  plane_proposals: 3         # planes regressed from the global feature, distances fed to the heads (symlit's; 0: the paper's)
  global_pool: max           # PointNet's max pooling (symlit's; mean: DenseFusion's)
  axes: ${..axes}
  batch_norm: true           # point-wise batch normalisation (PointNet's, symlit's; false: DenseFusion's none)
