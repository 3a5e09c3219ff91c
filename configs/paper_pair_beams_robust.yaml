# Demo 7 of the design tool (robust design in geometry): the two PLA beams that demo 5
# designed (configs/paper_pair_beams_design.yaml; its designed dimensions, to a
# micrometre), now to select element 1 at slow rates and element 2 at fast rates in
# both directions, with the critical rates inside the gap 22-30 mm/s, when each beam
# is printed with its thickness off by up to 0.03 mm (the whole profile at once) and
# its apex by up to 0.1 mm. The loss asks it of 8 drawn prints (their laws from the
# step's linearisation); the report gives the Monte-Carlo probability, over 200 other
# draws with every drawn beam's law recomputed by the rod model, that a printed chain
# meets all four targets, before and after. Error model: docs/design.md, "Robust
# design in geometry". Units: mm, N, s.
#   chaindiff design configs/paper_pair_beams_robust.yaml --out results/beams/robust.yaml
name: paper_pair_beams_robust
chain:
  damping: 0.015
  elements:
    - {law: curved_beam, span: 80, apex: 3.601, thickness: [0.576, 0.410, 0.419], width: 2.309, beams: 2, material: PLA}
    - {law: curved_beam, span: 80, apex: 3.297, thickness: [0.470, 0.615, 0.511], width: 1.834, beams: 2, material: PLA}
motor:
  rates: [1.0, 100.0]
critical:
  rates: [1.0, 200.0]
design:
  vary: geometry
  geometry: [apex, thickness, width]
  printer: {min_thickness: 0.4, max_span: 80, max_width: 10}
  targets:
    - {direction: extend, element: 1, rates: [5.0, 22.0]}
    - {direction: extend, element: 2, rates: [30.0, 60.0]}
    - {direction: contract, element: 1, rates: [5.0, 22.0]}
    - {direction: contract, element: 2, rates: [30.0, 60.0]}
  robust: {thickness: 0.03, apex: 0.1, motor: 0.0, samples: 4, mc: 200, seed: 0}
  learning_rate: 0.008
  steps: 100
