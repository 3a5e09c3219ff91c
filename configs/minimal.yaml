# The minimal scene of the foundation issue: one tri-linear and one polynomial
# element. Units: mm, N, s.
chain:
  damping: 0.015          # N s/mm; a number, or a list with one value per inner node
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.05}
    - {law: polynomial, coeffs: [0.0, 0.60, -0.158, -0.00185, 0.00174]}
