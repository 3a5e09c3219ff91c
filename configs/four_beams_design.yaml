# Demo 6 of the design tool: four PLA double curved beams, every one of the 576 cycles
# achievable in a 1-100 mm/s motor range with every stage interval at least 2 mm/s
# wide, verified by an atlas replaying every cycle. The beams start as demo 2's
# quintics do (configs/four_element_design.yaml): one shape (span 80, apex 3.0,
# thickness 0.45 / 0.42 / 0.45 mm clamp to midpoint) at widths in the ratio of demo 2's
# forces, 0.30 : 0.33 : 0.42 : 0.62. The design moves each beam's apex, thickness
# profile and width (20 parameters) under a printer's bounds (thickness >= 0.4 mm,
# span <= 80 mm, width <= 10 mm) and PLA's allowable strain (docs/design.md, demo 6).
# Units: mm, N, s.
#   chaindiff design configs/four_beams_design.yaml --out results/beams/four.yaml
name: four_beams_design
chain:
  damping: 0.015
  elements:
    - {law: curved_beam, span: 80, apex: 3.0, thickness: [0.45, 0.42, 0.45], width: 1.70, beams: 2, material: PLA}
    - {law: curved_beam, span: 80, apex: 3.0, thickness: [0.45, 0.42, 0.45], width: 1.87, beams: 2, material: PLA}
    - {law: curved_beam, span: 80, apex: 3.0, thickness: [0.45, 0.42, 0.45], width: 2.38, beams: 2, material: PLA}
    - {law: curved_beam, span: 80, apex: 3.0, thickness: [0.45, 0.42, 0.45], width: 3.51, beams: 2, material: PLA}
motor:
  rates: [1.0, 100.0]
design:
  vary: geometry
  geometry: [apex, thickness, width]
  printer: {min_thickness: 0.4, max_span: 80, max_width: 10}
  cycles: all
  motor: {rates: [1.0, 100.0]}
  min_interval: 2.0
  constraints: {ordered: true}
  learning_rate: 0.01
  steps: 300
