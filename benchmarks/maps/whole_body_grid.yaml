# The whole body's forward and backward outcomes on a 0.025 m/s grid from 0.3 to
# 1.0 m/s (58 runs): a bisection assumes one threshold, a grid shows the holes.
name: whole_body_grid
models: [whole_body]
directions_deg: [0.0, 180.0]
magnitudes_mps: [0.3, 0.325, 0.35, 0.375, 0.4, 0.425, 0.45, 0.475, 0.5, 0.525, 0.55,
                 0.575, 0.6, 0.625, 0.65, 0.675, 0.7, 0.725, 0.75, 0.775, 0.8, 0.825,
                 0.85, 0.875, 0.9, 0.925, 0.95, 0.975, 1.0]
