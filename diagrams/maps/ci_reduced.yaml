# The CI-sized map of the reduced model: 4 runs (forward and backward, a push it
# recovers and one it does not), a few seconds.
name: ci_reduced
models: [reduced]
directions_deg: [0.0, 180.0]
magnitudes_mps: [0.4, 1.8]
