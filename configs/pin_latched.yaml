# The paper's pin experiment (Fig. 3), latched: two tri-linear elements whose phase
# slopes (f_max/eps_max = 0.165, 0.29 N/mm) exceed the other's spinodal slope
# (0.085, 0.149 N/mm), so every intermediate state (0s, s0, 1s, s1) is stable (K_eq
# criterion) and transitions are smooth. pin_released.yaml is the same pair with the
# series springs active. Compare them under one cycle:
#   chaindiff compare configs/pin_latched.yaml configs/pin_released.yaml --rate 10
# Units: mm, N, s.
name: pin_latched
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 10.0, f_min: -0.35}
    - {law: trilinear, eps_max: 2.0, f_max: 0.58, eps_min: 10.0, f_min: -0.61}
