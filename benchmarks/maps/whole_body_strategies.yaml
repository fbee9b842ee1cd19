# The whole body without stepping: the ankle and hip strategies, and the ankle alone,
# forward and backward, bisected to 0.02 m/s.
name: whole_body_strategies
models: [whole_body]
strategies: [ankle_hip, ankle]
directions_deg: [0.0, 180.0]
bisection: {low_mps: 0.1, high_mps: 0.8, tolerance_mps: 0.02}
