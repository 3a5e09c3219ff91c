# The paper's pin experiment (Fig. 3), released: the pair of pin_latched.yaml with its
# serially connected springs active (0.12 and 0.3 N/mm, stiffer than each spinodal
# branch, so no fold). The springs soften the stable branches and steepen the
# spinodal ones, so the intermediate states become unstable and every transition
# snaps through; the critical forces are unchanged. Units: mm, N, s.
name: pin_released
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.33, eps_min: 10.0, f_min: -0.35, series_spring: 0.12}
    - {law: trilinear, eps_max: 2.0, f_max: 0.58, eps_min: 10.0, f_min: -0.61, series_spring: 0.3}
