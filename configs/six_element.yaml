# A six-element chain tuned with the quasi-steady rule of docs/model.md ("Stages"), as
# configs/five_element.yaml is: the gaps (f_{i+1} - f_i) / (2 i) increase along the
# chain, each 1.5 times the one before,
#   0.015 < 0.0225 < 0.0333 < 0.05 < 0.075 N,
# giving quasi-steady critical rates near 2 N g_i / c = 12, 18, 27, 40 and 60 mm/s.
# Contraction mirrors it with |f_min|. (6!)^2 = 518 400 complete cycles; the motor
# range is 1-400 mm/s. Its atlas is a job for many processes (docs/methods.md, "The
# atlas"). Units: mm, N, s.
name: six_element
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.30, eps_min: 6.0, f_min: -0.30}
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.33}
    - {law: trilinear, eps_max: 2.0, f_max: 0.42, eps_min: 6.0, f_min: -0.42}
    - {law: trilinear, eps_max: 2.0, f_max: 0.62, eps_min: 6.0, f_min: -0.62}
    - {law: trilinear, eps_max: 2.0, f_max: 1.02, eps_min: 6.0, f_min: -1.02}
    - {law: trilinear, eps_max: 2.0, f_max: 1.77, eps_min: 6.0, f_min: -1.77}
motor:
  rates: [1.0, 400.0]
