# Demo 2 of the design tool: four quintic elements (the extrema of four_element.yaml,
# built with polynomial_with_extrema) tuned so that every one of the 576 cycles is
# achievable within a motor range of 5-60 mm/s with every stage interval at least
# 2 mm/s wide, verified at the end by an atlas (every cycle replayed).
# The loss asks, from rest in every binary state, that the candidates win in order
# of their index along |v|, each over at least 1.5 x 2 mm/s of the motor range
# (the atlas's stages start from moving handoffs, whose intervals differ).
# The laws move in the Bernstein basis, with L-BFGS steps. Measured: the rest-start
# goal is met at step 46 (about 6 min on 2 cores with both atlases), and the atlas
# gets 432 of 576 cycles, every achievable one with intervals of at least 2.22 mm/s
# (README, demo 2). Adam in the monomial basis got 408 in 500 steps (20 min).
# Units: mm, N, s.
name: four_element_design
chain:
  damping: 0.015
  elements:
    - {law: polynomial, coeffs: [0.0, 0.3, -0.075, 0.0006944444444, -0.0006944444444, 0.0001736111111]}
    - {law: polynomial, coeffs: [0.0, 0.33, -0.0825, 0.0007638888889, -0.0007638888889, 0.0001909722222]}
    - {law: polynomial, coeffs: [0.0, 0.42, -0.105, 0.0009722222222, -0.0009722222222, 0.0002430555556]}
    - {law: polynomial, coeffs: [0.0, 0.62, -0.155, 0.001435185185, -0.001435185185, 0.0003587962963]}
motor:
  rates: [5.0, 60.0]
design:
  cycles: all
  motor: {rates: [5.0, 60.0]}
  min_interval: 2.0
  steps: 300
  basis: bernstein
  optimizer: lbfgs
  learning_rate: 0.3
  constraints: {ordered: true, bistable: true}
