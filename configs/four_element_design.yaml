# Demo 2 of the design tool: four quintic elements (the extrema of four_element.yaml,
# built with polynomial_with_extrema) tuned so that every one of the 576 cycles is
# achievable within a motor range of 5-60 mm/s with every stage interval at least
# 2 mm/s wide, verified at the end by an atlas (every cycle replayed).
# The loss asks, from rest in every binary state, that the candidates win in order
# of their index along |v|, each over at least 1.5 x 2 mm/s of the motor range
# (the atlas's stages start from moving handoffs, whose intervals differ). Once those
# intervals are there, it also asks that each winner snaps alone: when it has entered
# its new phase, every other element is still 2 % of its spinodal width inside its own
# (the snap of one element, with the motor still running, can drag a neighbour
# across its threshold; the first crossing alone does not see that).
# The laws move in the Bernstein basis, with L-BFGS steps. Measured (docs/design.md, demo 2):
# the intervals are there at step 46, the goal is met at step 116 (441 s; 559 s with
# both atlases, 2 cores), and the atlas goes from 144 to 576 of 576 cycles, the
# narrowest interval 2.47 mm/s.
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
