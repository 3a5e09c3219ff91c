# The two-element chain of the paper's experiment (Geron, Ben-Haim et al., Table 1),
# as a tri-linear pair derived from the table. Units: mm, N, s.
#
# Derivation (c = 15 N s/m = 0.015 N s/mm; equal eps_max, k_i = f_max,i / eps_max,
# which the closed forms do not depend on):
#   Extension, rows 1-2: v_asym = 26.17, v_trans = 26.44 mm/s.
#     The transcendental form is v_t [1 - exp(-A / v_t)] = v_asym with A = 4 Fbar / c,
#     so A = -v_t ln(1 - v_asym / v_t) = 121.203 mm/s and Fbar = c A / 4 = 0.454525 N.
#     The asymptotic form v_asym = 2 (1 - beta) Fbar / c gives beta = 0.568175, hence
#     f_max,1 = 2 Fbar beta / (1 + beta) = 0.329363 N, f_max,2 = 2 Fbar / (1 + beta) = 0.579686 N.
#   Contraction, rows 1-2: v_asym = 27.51, v_trans = 27.79 mm/s, with chaindiff's
#   convention (docs/paper.md, "Table 1"): beta = 1 - (f_min,1 - f_min,2) / f_max,2
#   and ṽ = c|v| / Fbar as in extension, and the exact tri-linear exponent
#   2 (r_1 + r_2) / ṽ, r_i = |f_min,i| / f_max,i (it is 4 / ṽ in extension).
#     v_asym gives f_min,1 - f_min,2 = c v_asym f_max,2 / (2 Fbar) = 0.263141 N;
#     v_trans gives r_1 + r_2 = -(c v_t / (2 Fbar)) ln(1 - v_asym / v_t) = 2.108277,
#     hence f_min,1 = -0.347460 N, f_min,2 = -0.610601 N.
# eps_max = 2 mm and eps_min = 6 mm are the paper's order of magnitude; they do not
# enter the closed forms. k1 defaults to f_max / eps_max, as in the paper's analysis.
name: paper_two_element
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.3293631516, eps_min: 6.0, f_min: -0.3474604887}
    - {law: trilinear, eps_max: 2.0, f_max: 0.5796859561, eps_min: 6.0, f_min: -0.6106007391}
input:
  # The paper's three experimental rates were 24, 26 and 29 mm/s; this is the
  # slow cycle 00 -> 10 -> 11 -> 01 -> 00.
  schedule: [[0.0, 0.8, 24.0], [0.8, 1.6, -24.0]]
critical:
  rates: [0.0, 1000.0]
