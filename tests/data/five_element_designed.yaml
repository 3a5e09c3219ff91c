# Demo 4's output of 2026-12-18 (docs/design.md), shipped for the plan and stroke tests: its atlas counts 14 400 of 14 400 cycles at 5-120 mm/s; its complete cycles take the motor down to L = -9.69 mm.
# five_element_design, designed by chaindiff (step limit (300) reached)
# chaindiff 0.1.0, from configs/five_element_design.yaml (sha256 f156d40ec99f405a2f915be15877beb463e522fdefdd9562e3807704cf6645ec)
name: five_element_design
chain:
  damping: 0.015
  elements:
  - law: polynomial
    coeffs: [0.0, 0.17327446672049304, -0.011667506896388749, -0.00996077447208131,
      -6.86060588343015e-05, 0.0001669559058453459]
  - law: polynomial
    coeffs: [0.0, 0.23692927139016134, -0.03353692952003157, -0.00824762761897077,
      -0.0001814077479646006, 0.00018434218329155765]
  - law: polynomial
    coeffs: [0.0, 0.3918714314191263, -0.08951436857722299, -0.004405383157569658,
      -0.00019383422378084286, 0.000205604178228701]
  - law: polynomial
    coeffs: [0.0, 0.6245009729114865, -0.1091339403993134, -0.01743197730011481, 0.0008586278341691819,
      0.00027399943149616473]
  - law: polynomial
    coeffs: [0.0, 1.357094932056137, -0.3683532872127036, 0.008942312950997776, -0.0019358310822719963,
      0.0005633539613376353]
critical:
  rates: [0.0, 1000.0]
motor:
  rates: [5.0, 120.0]
