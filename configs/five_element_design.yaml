# Demo 4 of the design tool: five quintic elements (the extrema of five_element.yaml,
# built with polynomial_with_extrema) tuned so that every one of the 14 400 cycles is
# achievable within a motor range of 3-120 mm/s and a stroke of -15 to 50 mm (the
# chain's length L; its complete cycles go below zero length: the last element to
# snap back needs its f_min of about -1.2 N, which compresses every closed one), with
# every stage interval at least 2 mm/s wide, verified at the end by an atlas (every
# cycle replayed). (The motor's floor was 5 mm/s until 2026-12-23: there the narrowest
# stage, element 1 from 00111, is cut by the floor, and whether it reached 2 mm/s was
# up to rounding: 2.015 mm/s in one run, 1.14 in the next; docs/design.md.) The loss is
# demo 2's (docs/design.md): from rest in every binary state the candidates win in
# order of their index along |v|, and each winner snaps alone; then, in up to two
# rounds, the atlas's stages that fail or are narrowest from moving handoffs join it
# (docs/design.md, "Stages from moving handoffs").
# Units: mm, N, s.
name: five_element_design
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
design:
  cycles: all
  motor: {rates: [3.0, 120.0]}
  min_interval: 2.0
  steps: 300
  basis: bernstein
  optimizer: lbfgs
  learning_rate: 0.3
  constraints: {ordered: true, bistable: true}
  handoffs: {rounds: 2, stages: 16, steps: 100}
