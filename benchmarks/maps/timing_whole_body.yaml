# Timing: 4 whole-body runs (benchmarks/README.md, runs per second with 1 and 2
# workers).
name: timing_whole_body
models: [whole_body]
directions_deg: [0.0, 180.0]
magnitudes_mps: [0.4, 0.7]
