# The whole-body bisection with two seeded perturbations beside each nominal run
# (push size +-5 %, start +-20 ms, height +-5 cm, initial CoM velocity +-0.02 m/s):
# a magnitude counts as recovered only when all three runs recover.
name: whole_body_perturbed
models: [whole_body]
directions_deg: [0.0, 180.0]
bisection: {low_mps: 0.2, high_mps: 1.4, tolerance_mps: 0.05}
perturbation: {seed: 0, count: 2}
