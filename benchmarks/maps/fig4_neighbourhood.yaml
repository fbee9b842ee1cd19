# The pushes around the paper's Fig 4 push on the whole body (it supersedes
# benchmarks/whole_body_robustness.py): 1.30 to 1.61 m g for 0.05 s, in steps of
# 0.01 m g, forward and backward (64 runs). Delta-v = k g 0.05 s for k m g.
name: fig4_neighbourhood
models: [whole_body]
directions_deg: [0.0, 180.0]
magnitudes_mps: [0.63765, 0.64256, 0.64746, 0.65237, 0.65727, 0.66218, 0.66708, 
                 0.67199, 0.67689, 0.68180, 0.68670, 0.69161, 0.69651, 0.70142, 0.70632, 0.71123, 
                 0.71613, 0.72104, 0.72594, 0.73085, 0.73575, 0.74066, 0.74556, 0.75047, 0.75537, 
                 0.76028, 0.76518, 0.77009, 0.77499, 0.77990, 0.78480, 0.78971]
