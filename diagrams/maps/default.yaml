# balance-mpc map's default: the reduced model's forward and backward thresholds,
# bisected from 0.2 to 1.6 m/s of Delta-v to 0.02 m/s (16 runs or so, about a minute).
name: reduced_forward_backward
models: [reduced]
directions_deg: [0.0, 180.0]
bisection: {low_mps: 0.2, high_mps: 1.6, tolerance_mps: 0.02}
push_durations_s: [0.05]
