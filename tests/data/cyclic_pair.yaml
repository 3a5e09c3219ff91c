# A pair whose element 1 is fitted to a test machine's export of three loading cycles
# (cyclic_export.csv, written by make_cyclic_export.py; docs/scenes.md, "Polynomial
# laws"): `chaindiff fit tests/data/cyclic_pair.yaml` shows the fit, its residual and
# where the data end. Element 2 is the stronger, so that driven far enough element 1
# leaves the range its data cover (0 to 8 mm) before element 2 snaps.
name: cyclic_pair
chain:
  damping: 0.015
  elements:
    - law: polynomial
      fit:
        csv: cyclic_export.csv
        columns: {eps: Extension, force: Load}
        units: {eps: mm, force: kN}
        degree: 5
    - {law: trilinear, eps_max: 2.0, f_max: 1.5, eps_min: 6.0, f_min: -0.6}
