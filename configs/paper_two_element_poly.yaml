# Quintic laws with the same extrema as the tri-linear pair of paper_two_element.yaml
# (eps_max = 2 mm, eps_min = 6 mm, f_max = 0.32936 / 0.57969 N, f_min = -0.34746 /
# -0.61060 N). The paper's fits to its measured curves are not published; these are
# built with chaindiff.polynomial_with_extrema: F(0) = 0, slope 2 f_max / eps_max at
# the origin (a curved beam is stiffest at the start), and exactly these extrema.
# Their integrated critical rates are in docs/paper.md; issue 4's design demo tunes them
# to the paper's Table 1 row 3 (25.59 extension, -26.30 contraction). Units: mm, N, s.
name: paper_two_element_poly
chain:
  damping: 0.015
  elements:
    - {law: polynomial, coeffs: [0.0, 0.3293631516, -0.08309484361, 0.001621200375, -0.001055658591, 0.0002167861657]}
    - {law: polynomial, coeffs: [0.0, 0.5796859561, -0.146209605, 0.002808886592, -0.001842799623, 0.0003801926583]}
input:
  schedule: [[0.0, 0.8, 24.0], [0.8, 1.6, -24.0]]
