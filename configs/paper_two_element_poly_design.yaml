# Demo 1 of the design tool: tune the quintic pair of paper_two_element_poly.yaml so
# that its integrated critical rates are the paper's Table 1 row 3 (25.59 mm/s
# extension, -26.30 mm/s contraction) within +-0.02 mm/s, keeping eps_max, f_max,
# eps_min and f_min of each element close to the derived pair's.
# The targets leave a gap of +-0.015 mm/s around each critical rate; the loss pulls
# the critical rate of the pair into the middle half of that gap. Units: mm, N, s.
#
# The issue asks for the extrema within 2 %. With 2 % this quintic pair gets no
# lower than 27.04 / -28.49 mm/s (300 steps; the 2 % bound is active on f_max and
# f_min of both elements): row 3 lies below the tri-linear rows 1-2, and a quintic
# with the same extrema is stiffer in phase 0. The smallest tolerance that reached
# row 3 in our runs is 6.5 % (5 % gets to 25.610 / -26.309, at the edge).
name: paper_two_element_poly_design
chain:
  damping: 0.015
  elements:
    - {law: polynomial, coeffs: [0.0, 0.3293631516, -0.08309484361, 0.001621200375, -0.001055658591, 0.0002167861657]}
    - {law: polynomial, coeffs: [0.0, 0.5796859561, -0.146209605, 0.002808886592, -0.001842799623, 0.0003801926583]}
design:
  tune: [1, 2]
  targets:
    - {direction: extend, element: 1, rates: [5.0, 25.575]}
    - {direction: extend, element: 2, rates: [25.605, 60.0]}
    - {direction: contract, element: 1, rates: [5.0, 26.285]}
    - {direction: contract, element: 2, rates: [26.315, 60.0]}
  margin: 1.0e-6
  constraints: {extrema_tolerance: 0.065}
  steps: 300
  learning_rate: 0.01
