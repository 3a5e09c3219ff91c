"""Measured data as a test machine exports it (`chaindiff._measured`): the shipped
export `tests/data/tensile_export.csv` (a comment, a header row, a units row,
semicolons, time / extension / load / cycle columns, load in kN, four loading cycles)
was written from a known quintic F(e) = 0.6 e - 0.158 e^2 - 0.00185 e^3 + 0.00174 e^4
- 1e-5 e^5 (N, mm) with 13 significant digits, so a fit of all its cycles together
must give back that quintic; the same numbers laid out otherwise must read the same."""

from pathlib import Path

import numpy as np
import pytest
import yaml

import chaindiff as cd
from chaindiff._measured import MeasuredDataError, read_force_curve

DATA = Path(__file__).resolve().parent / "data"
EXPORT = DATA / "tensile_export.csv"
QUINTIC = [0.0, 0.6, -0.158, -0.00185, 0.00174, -0.00001]


def test_an_export_fits_back_the_law_it_was_written_from():
    eps, force = read_force_curve(EXPORT, eps="Extension", force="Load", units={"force": "kN"})
    assert eps.size == 164  # four cycles of 41 rows, loading and unloading
    assert eps.min() == 0.0 and eps.max() == 9.0
    # every force in N, to the file's 13 digits, is the quintic's at its elongation
    np.testing.assert_allclose(force, np.polynomial.polynomial.polyval(eps, QUINTIC), rtol=1e-12, atol=1e-15)
    law = cd.fit_polynomial(eps, force, degree=5)
    # 13 significant digits in the file: the coefficients to 1e-9 of the largest
    np.testing.assert_allclose(np.asarray(law.coeffs), QUINTIC, rtol=0, atol=1e-9 * 0.6)


def test_the_same_numbers_in_other_layouts_read_the_same(tmp_path):
    eps, force = read_force_curve(EXPORT, eps="Extension", force="Load", units={"force": "kN"})
    kn = force / 1000.0
    plain = tmp_path / "plain.csv"  # no header: columns by index, comma
    plain.write_text("\n".join(f"{e:.17g},{f:.17g}" for e, f in zip(eps, kn)))
    tabs = tmp_path / "tabs.tsv"  # a header, tabs, the columns in another order, mN scale
    tabs.write_text(
        "force_mN\ttime_s\teps_m\n" + "\n".join(f"{f * 1e6:.17g}\t0\t{e / 1e3:.17g}" for e, f in zip(eps, kn))
    )
    for e, f in (
        read_force_curve(plain, units={"force": "kN"}),
        read_force_curve(plain, scale={"force": 1000.0}),
        read_force_curve(tabs, eps="eps_m", force="force_mN", units={"eps": "m", "force": "mN"}),
        read_force_curve(tabs, eps=2, force=0, scale={"eps": 1e3, "force": 1e-3}),
    ):
        np.testing.assert_allclose(e, eps, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(f, force, rtol=1e-15, atol=1e-18)


def test_a_header_row_is_read_not_refused(tmp_path):
    """What the issue found refused ("could not convert string 'eps_mm' to float64")."""
    path = tmp_path / "with_header.csv"
    path.write_text("eps_mm,force_N\n0,0\n1,0.25\n2,0.1\n")
    eps, force = read_force_curve(path)
    np.testing.assert_array_equal(eps, [0, 1, 2])
    np.testing.assert_array_equal(force, [0, 0.25, 0.1])


def test_a_scene_fits_the_export_by_column_names_and_units(tmp_path):
    scene = {
        "chain": {
            "damping": 0.015,
            "elements": [
                {"law": "trilinear", "eps_max": 2.0, "f_max": 0.33, "eps_min": 6.0, "f_min": -0.35},
                {
                    "law": "polynomial",
                    "fit": {
                        "csv": str(EXPORT),
                        "columns": {"eps": "Extension", "force": "Load"},
                        "units": {"eps": "mm", "force": "kN"},
                    },
                },
            ],
        }
    }
    law = cd.parse_scene(scene).laws[1]
    np.testing.assert_allclose(np.asarray(law.coeffs), QUINTIC, rtol=0, atol=1e-9 * 0.6)

    def refused(fit):
        data = yaml.safe_load(yaml.safe_dump(scene))
        data["chain"]["elements"][1]["fit"] = {"csv": str(EXPORT), **fit}
        with pytest.raises(cd.SceneError) as err:
            cd.parse_scene(data)
        return str(err.value)

    msg = refused({"columns": {"eps": "Extension", "force": "Force"}})
    assert "chain.elements[1].fit" in msg and "'Force'" in msg and "'Load'" in msg  # names what there is
    assert "units.force" in refused({"columns": {"eps": "Extension", "force": "Load"}, "units": {"force": "kg"}})
    assert "not both" in refused({"columns": {"eps": 1, "force": 2}, "units": {}, "scale": {}})
    assert "chain.elements[1].fit.columns" in refused({"columns": {"extension": 1}})


def test_a_row_that_is_not_a_number_is_named(tmp_path):
    path = tmp_path / "broken.csv"
    path.write_text("eps,force\n0,0\n1,0.25\n2,n/a\n")
    with pytest.raises(MeasuredDataError, match=r"data row 3: column 1 is 'n/a'"):
        read_force_curve(path)
    with pytest.raises(MeasuredDataError, match="no header row"):
        bare = tmp_path / "no_header.csv"
        bare.write_text("0,0\n1,0.25\n")
        read_force_curve(bare, eps="eps")
