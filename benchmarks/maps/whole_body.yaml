# The whole body's forward and backward thresholds, bisected to 0.04 m/s (about 16
# runs of ~8 s each on one core).
name: whole_body
models: [whole_body]
directions_deg: [0.0, 180.0]
bisection: {low_mps: 0.2, high_mps: 1.4, tolerance_mps: 0.04}
