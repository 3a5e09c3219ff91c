# Demo 1 of the design tool: tune the quintic pair of paper_two_element_poly.yaml so
# that its integrated critical rates are the paper's Table 1 row 3 (25.59 mm/s
# extension, -26.30 mm/s contraction) within +-0.02 mm/s, keeping eps_max, f_max,
# eps_min and f_min of each element within 2 % of the derived pair's.
# The targets leave a gap of +-0.015 mm/s around each critical rate; the loss pulls
# the critical rate of the pair into the middle half of that gap. Units: mm, N, s.
#
# A quintic cannot do it: with F(0) = 0 and its four extrema fixed it has one shape
# parameter left (its initial slope), which moves the two critical rates in opposite
# directions; with 2 % on the extrema it gets no lower than about 27.0 / -28.5 mm/s
# (docs/design.md, demo 1). So the laws are raised to degree 7 (`degree: 7`, the same laws at
# the start) and moved in the Bernstein basis (`basis: bernstein`, well conditioned
# where degree-7 monomial terms cancel), with L-BFGS steps.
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
  constraints: {extrema_tolerance: 0.02}
  degree: 7
  basis: bernstein
  optimizer: lbfgs
  learning_rate: 0.3
  steps: 600
