# The reduced model's forward and backward outcomes on a 0.05 m/s grid from 0.3 to
# 1.6 m/s (54 runs): a bisection assumes one threshold, a grid shows the holes.
name: reduced_grid
models: [reduced]
directions_deg: [0.0, 180.0]
magnitudes_mps: [0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15, 1.2, 1.25, 1.3, 1.35, 1.4, 1.45, 1.5, 1.55, 1.6]
