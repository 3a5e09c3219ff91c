# paper_two_element_poly_design, designed by chaindiff (every goal met (margin 1e-06) at step 347)
name: paper_two_element_poly_design
chain:
  damping: 0.015
  elements:
  - law: polynomial
    coeffs: [0.0, 0.5839458816992646, -0.4966956807432209, 0.2633772633271358, -0.0821847973064441,
      0.013240977256415359, -0.0010240182690828827, 3.027210731823215e-05]
  - law: polynomial
    coeffs: [0.0, 0.5879862336723842, -0.14991462460538074, -0.005250607117441497,
      0.002912042129604787, -0.0004234233525407062, 1.967846675519278e-05, 3.5950721499438003e-06]
critical:
  rates: [0.0, 1000.0]
motor:
  rates: [1.0, 100.0]
