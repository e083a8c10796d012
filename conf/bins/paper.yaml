# Evaluation bins of the paper (DESIGN.md section 4): bin edges.
occlusion: [0.6, 0.8]            # occlusion degree: < 60 %, 60-80 %, >= 80 %
circumference: [0.10, 0.15]      # m, visible circumference: < 10 cm, 10-15 cm, >= 15 cm
