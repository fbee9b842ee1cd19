# Timing: 8 reduced-model runs (benchmarks/README.md, runs per second with 1 and 2
# workers).
name: timing_reduced
models: [reduced]
directions_deg: [0.0, 180.0]
magnitudes_mps: [0.3, 0.6, 0.9, 1.2]
