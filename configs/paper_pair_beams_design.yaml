# Demo 5 of the design tool: the paper's pair as two PLA double curved beams
# (docs/design.md, "Designing in geometry"). Starting from two profiled beams of
# span 80 mm (critical rates +28.57 / -12.16 mm/s at the paper's damping), move each
# element's apex, thickness profile (three values, clamp to midpoint) and width until
# the critical rates are the paper's Table 1 row 3, 25.59 mm/s extending and
# -26.30 mm/s contracting, within +-0.05 mm/s, while a printer can make them:
# thickness at least 0.4 mm (one nozzle), span at most 80 mm, width at most 10 mm,
# and the largest strain over the chain's cycles within PLA's allowable 1.43 %.
# The targets leave a gap of +-0.03 mm/s around each critical rate; the loss pulls the
# pair's critical rate into the middle half of that gap. Units: mm, N, s.
#   chaindiff design configs/paper_pair_beams_design.yaml --out results/beams/paper_pair.yaml
name: paper_pair_beams_design
chain:
  damping: 0.015
  elements:
    - {law: curved_beam, span: 80, apex: 3.0, thickness: [0.45, 0.42, 0.45], width: 1.7, beams: 2, material: PLA}
    - {law: curved_beam, span: 80, apex: 3.0, thickness: [0.50, 0.46, 0.50], width: 2.2, beams: 2, material: PLA}
motor:
  rates: [1.0, 100.0]
critical:
  rates: [1.0, 200.0]
design:
  vary: geometry
  geometry: [apex, thickness, width]
  printer: {min_thickness: 0.4, max_span: 80, max_width: 10}
  targets:
    - {direction: extend, element: 1, rates: [5.0, 25.56]}
    - {direction: extend, element: 2, rates: [25.62, 60.0]}
    - {direction: contract, element: 1, rates: [5.0, 26.27]}
    - {direction: contract, element: 2, rates: [26.33, 60.0]}
  margin: 1.0e-6
  learning_rate: 0.008
  steps: 400
