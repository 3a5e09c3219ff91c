# Three tri-linear elements tuned like four_element.yaml: the gaps satisfy
# (f2 - f1)/2 < (f3 - f2)/4, so every element wins somewhere from 000 and from 111.
# `chaindiff atlas` finds all 36 cycles achievable for a motor range of 1-100 mm/s.
# Units: mm, N, s.
name: three_element
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.30, eps_min: 6.0, f_min: -0.30}
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.33}
    - {law: trilinear, eps_max: 2.0, f_max: 0.42, eps_min: 6.0, f_min: -0.42}
motor:
  rates: [1.0, 100.0]
