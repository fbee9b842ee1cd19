# The paper's Fig 4/5 scenario: 1.5 m g forward for 0.05 s at the CoM, Table I weights.
name: fig4
model: whole_body   # the humanoid in contact; "reduced" for the paper's LIP + flywheel
push:
  magnitude_body_weights: 1.5
  duration_s: 0.05
  start_time_s: 0.1
  direction_W: [1.0, 0.0, 0.0]
duration_s: 3.0
