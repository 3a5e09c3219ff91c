# The three-link mechanism of the paper's Fig. 5 on the tri-linear pair of
# paper_two_element.yaml (critical rates 26.44 / -27.79 mm/s): each element drives one
# joint, closed = elbow down (-30 deg), open = elbow up (+30 deg). A slow cycle
# (20 mm/s) and a fast one (32 mm/s) give the two travelling-wave orders:
#   chaindiff mechanism configs/three_link.yaml --rates 20,32
# Units: mm, N, s; angles in degrees.
name: three_link
chain:
  damping: 0.015
  elements:
    - {law: trilinear, eps_max: 2.0, f_max: 0.3293631516, eps_min: 6.0, f_min: -0.3474604887}
    - {law: trilinear, eps_max: 2.0, f_max: 0.5796859561, eps_min: 6.0, f_min: -0.6106007391}
mechanism: {kind: three_link, angles: [-30.0, 30.0]}
