# The reduced model's forward and backward thresholds with stepping, with the ankle
# and hip strategies alone, and with the ankle alone, bisected to 0.02 m/s.
name: reduced_strategies
models: [reduced]
strategies: [step, ankle_hip, ankle]
directions_deg: [0.0, 180.0]
bisection: {low_mps: 0.05, high_mps: 1.6, tolerance_mps: 0.02}
