# A ten-element chain tuned with the quasi-steady rule of docs/model.md ("Stages"),
# as configs/six_element.yaml is: the gaps (f_{i+1} - f_i) / (2 i) increase along the
# chain, each 1.5 times the one before,
#   0.015 < 0.0225 < 0.0333 < 0.05 < 0.075 < 0.1125 < 0.16875 < 0.253 < 0.380 N,
# giving quasi-steady critical rates near 2 N g_i / c = 20, 30, 44, 67, 100, 150, 225,
# 338 and 506 mm/s. Contraction mirrors it with |f_min|. (10!)^2 = 1.3e13 complete cycles: an
# atlas with rest handoffs counts them (`chaindiff atlas --handoff rest`, docs/methods.md,
# "Rest handoffs"). Units: mm, N, s.
name: ten_element
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.30, eps_min: 6.0, f_min: -0.30}
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.33}
    - {law: trilinear, eps_max: 2.0, f_max: 0.42, eps_min: 6.0, f_min: -0.42}
    - {law: trilinear, eps_max: 2.0, f_max: 0.62, eps_min: 6.0, f_min: -0.62}
    - {law: trilinear, eps_max: 2.0, f_max: 1.02, eps_min: 6.0, f_min: -1.02}
    - {law: trilinear, eps_max: 2.0, f_max: 1.77, eps_min: 6.0, f_min: -1.77}
    - {law: trilinear, eps_max: 2.0, f_max: 3.12, eps_min: 6.0, f_min: -3.12}
    - {law: trilinear, eps_max: 2.0, f_max: 5.4825, eps_min: 6.0, f_min: -5.4825}
    - {law: trilinear, eps_max: 2.0, f_max: 9.5325, eps_min: 6.0, f_min: -9.5325}
    - {law: trilinear, eps_max: 2.0, f_max: 16.366875, eps_min: 6.0, f_min: -16.366875}
motor:
  rates: [1.0, 1000.0]
