# Demo 8 of the design tool (docs/design.md, "Demo 8"): six quintic elements with the
# extrema of configs/six_element.yaml (the quasi-steady rule of docs/model.md, built
# with polynomial_with_extrema, e_max 2 mm, e_min 6 mm, as demo 4's are), tuned so
# that every one of the 518 400 cycles is achievable with rest handoffs
# (motor.handoff: rest; docs/methods.md, "Rest handoffs") within a motor range of
# 2-200 mm/s, every stage interval at least 2 mm/s wide; the loss asks 10 % more
# (2.2 mm/s) and every winner to snap alone with margin. The starting chain reaches
# every cycle, its narrowest interval 2.11 mm/s (element 1 from 001111, cut by the
# motor's floor). The loss's stages from rest are the rest-handoff atlas's own, so no
# rounds are needed; the verification is that atlas (every stage from rest, the cycles
# counted over the graph) and 20 cycles drawn at random, planned and replayed.
# Measured: every goal met at step 39, narrowest 2.23 mm/s, 7 min 49 s on 2 cores.
# compression: 3 checks phase 0 down to -6 mm (the safety check's cycle at -200 mm/s
# pushes element 5 to -4.0 mm, the default's edge); L-BFGS at 0.1, not demo 4's 0.3,
# whose first step left the goal far behind. At 3-120 mm/s, or from equal gaps in
# f_max, the goal was not reached (docs/design.md, "Demo 8"). Units: mm, N, s.
name: six_element_design
chain:
  damping: 0.015
  elements:
    - {law: polynomial, coeffs: [0, 0.3, -0.075, 0.0006944444444, -0.0006944444444, 0.0001736111111]}
    - {law: polynomial, coeffs: [0, 0.33, -0.0825, 0.0007638888888, -0.0007638888888, 0.0001909722222]}
    - {law: polynomial, coeffs: [0, 0.42, -0.105, 0.0009722222222, -0.0009722222222, 0.0002430555555]}
    - {law: polynomial, coeffs: [0, 0.62, -0.155, 0.001435185185, -0.001435185185, 0.0003587962963]}
    - {law: polynomial, coeffs: [0, 1.02, -0.255, 0.002361111111, -0.002361111111, 0.0005902777777]}
    - {law: polynomial, coeffs: [0, 1.77, -0.4425, 0.004097222222, -0.004097222222, 0.001024305555]}
motor:
  rates: [2.0, 200.0]
  handoff: rest
design:
  cycles: all
  motor: {rates: [2.0, 200.0]}
  min_interval: 2.0
  steps: 300
  basis: bernstein
  optimizer: lbfgs
  learning_rate: 0.1
  constraints: {ordered: true, bistable: true, compression: 3.0}
