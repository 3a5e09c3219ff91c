# A four-element chain hand-tuned with the quasi-steady rule of docs/model.md
# ("Stages"). Moving at a constant rate v, node j drifts at about (j/N) v, so element
# i carries about c v i(i-1)/(2N) more force than element 1: lines
# f_max,i - (c/2N) v i(i-1) in v, whose lower envelope names the winner. Every element
# wins somewhere from 0000 if the gaps satisfy
#   (f2 - f1)/2 < (f3 - f2)/4 < (f4 - f3)/6,
# here 0.015 < 0.0225 < 0.0333 N, giving quasi-steady critical rates near 8, 12 and
# 18 mm/s (the integrated ones are 6.2, 9.8 and 16.0). Contraction mirrors it with
# |f_min|. `chaindiff atlas` finds all 576 cycles achievable for a motor range of
# 1-100 mm/s; the paper's order 3,2,4,1 among them. Units: mm, N, s.
name: four_element
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.30, eps_min: 6.0, f_min: -0.30}
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 6.0, f_min: -0.33}
    - {law: trilinear, eps_max: 2.0, f_max: 0.42, eps_min: 6.0, f_min: -0.42}
    - {law: trilinear, eps_max: 2.0, f_max: 0.62, eps_min: 6.0, f_min: -0.62}
motor:
  rates: [1.0, 100.0]
