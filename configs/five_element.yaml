# A five-element chain hand-tuned with the quasi-steady rule of docs/model.md
# ("Stages"), extended to five elements: every element wins somewhere from 00000 if the
# gaps (f_{i+1} - f_i) / (2 i) increase along the chain; here
#   0.015 < 0.0225 < 0.0333 < 0.05 N
# (each 1.5 times the one before), giving quasi-steady critical rates near
# 2 N g_i / c = 10, 15, 22 and 33 mm/s. Contraction mirrors it with |f_min|.
# (5!)^2 = 14 400 complete cycles; the motor range is 1-200 mm/s. Units: mm, N, s.
name: five_element
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.30, eps_min: 6.0, f_min: -0.30}
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.33}
    - {law: trilinear, eps_max: 2.0, f_max: 0.42, eps_min: 6.0, f_min: -0.42}
    - {law: trilinear, eps_max: 2.0, f_max: 0.62, eps_min: 6.0, f_min: -0.62}
    - {law: trilinear, eps_max: 2.0, f_max: 1.02, eps_min: 6.0, f_min: -1.02}
motor:
  rates: [1.0, 200.0]
