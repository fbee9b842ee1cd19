# The CI-sized map of the whole body: 3 forward runs (about 10 s each), the second
# being the paper's Fig 4 push (1.5 m g for 0.05 s: 0.736 m/s).
name: ci_whole_body
models: [whole_body]
directions_deg: [0.0]
magnitudes_mps: [0.4, 0.736, 1.2]
