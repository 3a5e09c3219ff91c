# Demo 5 from polynomial laws: the paper pair's quintics (configs/paper_two_element_poly.yaml),
# designed in geometry. Each tuned element starts from the PLA double curved beam
# closest to its law (its fit: {beam: ...}, as `chaindiff fit` finds it: span 80 mm,
# three thickness values, thickness >= 0.4 mm, width 1-10 mm; the report says how far
# each beam is from the quintic it replaces), and the design then moves the beams'
# apex, thickness profile and width until the critical rates are Table 1 row 3,
# 25.59 / -26.30 mm/s within +-0.05, under the printer's bounds and PLA's allowable
# strain (docs/design.md, "Starting from laws"). Units: mm, N, s.
# Not a shipped demo: as it stands the design exits 1 (both beams past PLA's allowable
# strain, one complete cycle failing at 100 mm/s; docs/design.md, "Starting from laws").
#   chaindiff design tests/data/paper_pair_poly_beams_design.yaml --out results/beams/from_laws.yaml
name: paper_pair_poly_beams_design
chain:
  damping: 0.015
  elements:
    - law: polynomial
      coeffs: [0.0, 0.3293631516, -0.08309484361, 0.001621200375, -0.001055658591, 0.0002167861657]
      fit:
        beam: &beam
          material: PLA
          vary: [apex, thickness, width]
          bounds: {thickness: [0.4, 3.0], width: [1, 10]}
          span: 80
          profile: 3
    - law: polynomial
      coeffs: [0.0, 0.5796859561, -0.146209605, 0.002808886592, -0.001842799623, 0.0003801926583]
      fit:
        beam: *beam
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
