# Demo 3 of the design tool (robust design): the quintic pair of
# paper_two_element_poly.yaml must select element 1 at slow rates and element 2 at fast
# rates, in both directions, with the critical rates inside the gaps 28-36 mm/s
# (extension) and 30-38 mm/s (contraction), when every f_max and f_min may be off by up
# to 5 % (fabrication) and the motor by up to 1 mm/s. The loss asks it of 8 drawn
# chains over intervals widened by the motor error; the report gives the Monte-Carlo
# probability, over 400 other draws, that a fabricated chain meets all four targets,
# before and after. Error model: chaindiff/_robust.py. Units: mm, N, s.
name: robust_two_element_design
chain:
  damping: 0.015
  elements:
    - {law: polynomial, coeffs: [0.0, 0.3293631516, -0.08309484361, 0.001621200375, -0.001055658591, 0.0002167861657]}
    - {law: polynomial, coeffs: [0.0, 0.5796859561, -0.146209605, 0.002808886592, -0.001842799623, 0.0003801926583]}
design:
  targets:
    - {direction: extend, element: 1, rates: [5.0, 28.0]}
    - {direction: extend, element: 2, rates: [36.0, 60.0]}
    - {direction: contract, element: 1, rates: [5.0, 30.0]}
    - {direction: contract, element: 2, rates: [38.0, 60.0]}
  robust: {f_max: 0.05, f_min: 0.05, motor: 1.0, samples: 8, mc: 400, seed: 0}
  steps: 150
  learning_rate: 0.01
