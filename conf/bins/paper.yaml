# Evaluation bins of the paper (DESIGN.md section 4): bin edges, any number, increasing; the
# metrics file names the bins by them (occ_lt60, occ_60_80, occ_ge80, circ_lt10, ...).
occlusion: [0.6, 0.8]            # occlusion degree: < 60 %, 60-80 %, >= 80 %
circumference: [0.10, 0.15]      # m, visible circumference: < 10 cm, 10-15 cm, >= 15 cm
