# The evaluation protocol (DESIGN.md section 4).
_target_: symlit.metrics.SymmetryPR
distance_thresholds: [0.01, 0.02, 0.03, 0.04, 0.05]   # d_th, m
angle_threshold: 20.0                                  # degrees
occlusion_edges: ${bins.occlusion}
circumference_edges: ${bins.circumference}
num_thresholds: 1000                                   # confidence grid 0.001 ... 1.000
