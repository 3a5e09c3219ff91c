# Demo 4 with rest handoffs (docs/design.md, "Demo 4 with rest handoffs"): the scene
# of configs/five_element_design.yaml, its goal the same (all 14 400 cycles
# achievable in a motor range of 3-120 mm/s, every stage interval at least 2 mm/s
# wide), but each stage handed to the next at rest at zero force (motor.handoff:
# rest; docs/methods.md, "Rest handoffs"). The loss's stages from rest are then the
# atlas's own, so no rounds of stages from moving handoffs are needed; the
# verification is the rest-handoff atlas (every stage from rest, the cycles counted
# over the graph) and 20 cycles drawn at random, planned and replayed.
# Units: mm, N, s.
name: five_element_design_rest
chain:
  damping: 0.015
  elements:
    - {law: polynomial, coeffs: [0.0, 0.3, -0.075, 0.0006944444444, -0.0006944444444, 0.0001736111111]}
    - {law: polynomial, coeffs: [0.0, 0.33, -0.0825, 0.0007638888889, -0.0007638888889, 0.0001909722222]}
    - {law: polynomial, coeffs: [0.0, 0.42, -0.105, 0.0009722222222, -0.0009722222222, 0.0002430555556]}
    - {law: polynomial, coeffs: [0.0, 0.62, -0.155, 0.001435185185, -0.001435185185, 0.0003587962963]}
    - {law: polynomial, coeffs: [0.0, 1.02, -0.255, 0.002361111111, -0.002361111111, 0.0005902777778]}
motor:
  rates: [3.0, 120.0]
  stroke: [-15.0, 50.0]
  handoff: rest
design:
  cycles: all
  motor: {rates: [3.0, 120.0]}
  min_interval: 2.0
  steps: 300
  basis: bernstein
  optimizer: lbfgs
  learning_rate: 0.3
  constraints: {ordered: true, bistable: true}
