"""Measured data as a test machine exports it (`chaindiff._laws._measured`): the shipped
export `tests/data/tensile_export.csv` (a comment, a header row, a units row,
semicolons, time / extension / load / cycle columns, load in kN, four loading cycles)
was written from a known quintic F(e) = 0.6 e - 0.158 e^2 - 0.00185 e^3 + 0.00174 e^4
- 1e-5 e^5 (N, mm) with 13 significant digits, so a fit of all its cycles together
must give back that quintic; the same numbers laid out otherwise must read the same.
`tests/data/cyclic_export.csv` (metadata lines above the header, three cycles, a known
noise; written by `tests/data/make_cyclic_export.py`) reads as its generator wrote it,
counts three cycles, and a scene keeps its fit for `chaindiff fit`."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import chaindiff as cd
from chaindiff._cli import main
from chaindiff._laws import MeasuredDataError, read_force_curve
from chaindiff._plots import plot_fit, save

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


# -- an export with metadata, several cycles, and what a scene keeps of its fit ---------

CYCLIC = DATA / "cyclic_export.csv"  # written by tests/data/make_cyclic_export.py
CYCLIC_LAW = [0.0, 0.45, -0.1104, -0.001331, -0.0002315, 0.0001881]


def test_an_export_with_metadata_lines_reads_every_row_of_its_table():
    """Four metadata lines (one as wide as the table, with a number in it: 'Test
    speed;1;mm/s'), a header, a units row, semicolons, kN."""
    eps, force = read_force_curve(CYCLIC, eps="Extension", force="Load", units={"force": "kN"})
    assert eps.size == 250  # 1 + 3 cycles of 40 up, 3 dwelling, 40 down
    assert eps[0] == 0.0 and eps[40] == 8.0 and eps[41] == 7.997 and eps[-1] == 0.0
    noise = 0.002 * (-1.0) ** np.arange(eps.size)  # the generator's (N)
    # 7 significant digits of kN: rounded by at most 5e-7 of the load
    np.testing.assert_allclose(force, np.polynomial.polynomial.polyval(eps, CYCLIC_LAW) + noise, rtol=5e-7, atol=1e-12)
    # by index the same, and the time column is the first
    e2, t = read_force_curve(CYCLIC, eps=1, force=0)
    np.testing.assert_array_equal(e2, eps)
    np.testing.assert_allclose(t[:3], [0.0, 0.2, 0.4])
    with pytest.raises(MeasuredDataError, match=r"its columns are \['Time', 'Extension', 'Load'\]"):
        read_force_curve(CYCLIC, eps="Extension", force="Force")


def test_metadata_never_hides_a_data_row(tmp_path):
    """A headerless file starts at its first row of the table's width: a broken first
    row or a footer is an error, not skipped."""
    path = tmp_path / "footer.csv"
    path.write_text("0,0\n1,0.25\n2,0.1\nend,of test\n")
    with pytest.raises(MeasuredDataError, match=r"data row 4: column 0 is 'end'"):
        read_force_curve(path)
    path.write_text("0,n/a\n1,0.25\n2,0.1\n")
    with pytest.raises(MeasuredDataError, match=r"data row 1: column 1 is 'n/a'"):
        read_force_curve(path)
    path.write_text("Specimen;B3\nSpeed;1;mm/s\neps;F;t\n0;0;0\n1;0.25;1\n")  # metadata, header, data
    np.testing.assert_array_equal(read_force_curve(path, eps="eps", force="F")[1], [0.0, 0.25])


def test_loading_cycles_count_reversals_beyond_the_noise():
    eps, _ = read_force_curve(CYCLIC, eps="Extension", force="Load")
    assert cd.loading_cycles(eps) == 3
    eps, cycle = read_force_curve(EXPORT, eps="Extension", force="Cycle")  # the machine's own count
    assert cd.loading_cycles(eps) == cycle.max() == 4
    assert cd.loading_cycles(eps, noise=0.0) > 3  # the 3 um dwell jitter, taken at face value
    up = np.linspace(0.0, 9.0, 20)
    assert cd.loading_cycles(up) == 1 and cd.loading_cycles(up[::-1]) == 1  # a list of points
    assert cd.loading_cycles(np.concatenate([up, up[::-1]])) == 1  # load and unload: one cycle
    assert cd.loading_cycles(np.tile(np.concatenate([up, up[::-1]]), 4)) == 4
    assert cd.loading_cycles(np.concatenate([up, up[::-1], up])) == 2  # reloaded, not yet unloaded
    wobble = up + 0.05 * (-1.0) ** np.arange(up.size)  # 0.05 mm steps back: under 2 % of 9 mm
    assert cd.loading_cycles(np.concatenate([wobble, wobble[::-1]])) == 1


def _cyclic_scene(tmp_path, **extra):
    scene = {
        "name": "cyclic",
        "chain": {
            "damping": 0.015,
            "elements": [
                {"law": "trilinear", "eps_max": 2.0, "f_max": 1.5, "eps_min": 6.0, "f_min": -0.6},
                {
                    "law": "polynomial",
                    "fit": {
                        "csv": "cyclic_export.csv",
                        "columns": {"eps": "Extension", "force": "Load"},
                        "units": {"eps": "mm", "force": "kN"},
                    },
                    **extra,
                },
            ],
        },
    }
    (tmp_path / "cyclic_export.csv").write_bytes(CYCLIC.read_bytes())
    path = tmp_path / "cyclic.yaml"
    path.write_text(yaml.safe_dump(scene))
    return path


def test_a_scene_keeps_its_fits_and_their_trusted_range(tmp_path):
    scene = cd.load_scene(_cyclic_scene(tmp_path))
    assert list(scene.fits) == [1]  # element 2 (0-based 1) is fitted
    report = scene.fits[1]
    assert report.cycles == 3 and report.points == 250 and report.source == str(tmp_path / "cyclic_export.csv")
    trusted = np.asarray(scene.chain.law(1).trusted)
    np.testing.assert_allclose(trusted, report.trusted, rtol=1e-15)
    np.testing.assert_allclose(trusted, [-0.16004, 8.16204], rtol=1e-12)
    # a scene written back (a plan's) keeps the range with the coefficients
    again = cd.parse_scene(yaml.safe_load(yaml.safe_dump(cd.scene_dict(scene))))
    np.testing.assert_array_equal(np.asarray(again.chain.law(1).trusted), trusted)
    assert again.fits == {}  # no longer a fit: coefficients
    # `trusted:` replaces the data's range, knowingly
    wide = cd.load_scene(_cyclic_scene(tmp_path, trusted=[-1.0, 12.0]))
    np.testing.assert_array_equal(np.asarray(wide.chain.law(1).trusted), [-1.0, 12.0])
    assert wide.fits[1].trusted == (-1.0, 12.0)
    with pytest.raises(cd.SceneError, match=r"chain\.elements\[1\]\.trusted \(element 2\): must satisfy lo < hi"):
        cd.load_scene(_cyclic_scene(tmp_path, trusted=[5.0, 1.0]))
    coeffs = cd.parse_scene({"chain": {"damping": 0.01, "elements": [{"law": "polynomial", "coeffs": CYCLIC_LAW}]}})
    assert coeffs.fits == {} and np.all(np.abs(np.asarray(coeffs.chain.law(0).trusted)) == 1e9)
    assert "trusted" not in cd.scene_dict(coeffs)["chain"]["elements"][0]  # unbounded: not written


def test_the_fit_figure_shows_the_data_the_fit_beyond_them_and_the_residual(tmp_path):
    report = cd.load_scene(_cyclic_scene(tmp_path)).fits[1]
    fig = plot_fit(report, title="cyclic")
    top, bottom = fig.axes
    a, b = report.eps_range
    shaded = sorted((p.get_x(), p.get_x() + p.get_width()) for p in top.patches)
    assert len(shaded) == 2 and shaded[0][1] == a and shaded[1][0] == b  # no data outside [a, b]
    curve = top.lines[1].get_xdata()
    assert curve.min() < report.trusted[0] < a and curve.max() > report.trusted[1] > b  # the fit over and beyond
    (points,) = [line for line in bottom.lines if line.get_marker() == "."]
    np.testing.assert_array_equal(points.get_ydata(), report.residuals)
    path = save(fig, tmp_path / "fit.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 20_000


def test_the_fit_command_writes_a_figure_per_fitted_element_and_a_report(tmp_path, capsys):
    scene = DATA / "cyclic_pair.yaml"  # element 1 fitted to cyclic_export.csv beside it
    out = tmp_path / "out"
    assert main(["fit", str(scene), "--json", "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)  # one JSON document on stdout
    (fit,) = doc["fits"]
    assert fit["element"] == 1 and fit["cycles"] == 3 and fit["points"] == 250
    assert fit["source"] == str(CYCLIC) and doc["scene"] == "cyclic_pair"
    assert fit["rms_residual"] == pytest.approx(0.002, rel=1e-3)  # the file's noise (tests/test_fit.py)
    assert fit["eps_range"] == [0.0, 8.002] and fit["trusted"] == pytest.approx([-0.16004, 8.16204], rel=1e-12)
    assert Path(fit["figure"]) == out / "fit_element1.png" and (out / "fit_element1.png").stat().st_size > 20_000
    assert doc["provenance"]["scene_sha256"] == hashlib.sha256(scene.read_bytes()).hexdigest()
    assert json.loads((out / "fit.report.json").read_text()) == doc  # the report is the document
    assert sorted(p.name for p in out.iterdir()) == ["fit.report.json", "fit_element1.png"]
    # the text summary: one line per fitted element, then the files
    assert main(["fit", str(scene), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("element 1: degree-5 fit of 250 points in 3 loading cycles")
    assert "trusted for e in [-0.16, 8.162] mm" in text and f"wrote {out / 'fit.report.json'}" in text


def test_the_fit_command_refuses_a_scene_without_a_fitted_law(tmp_path, capsys):
    paper = Path(__file__).resolve().parents[1] / "configs" / "paper_two_element.yaml"
    assert main(["fit", str(paper), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no element's law is fitted to measured data" in err
    assert not (tmp_path / "out").exists()  # nothing written


@pytest.mark.slow  # 20-30 s of compilation
def test_critical_figure_runs_end_with_their_stage_inside_the_measured_range(tmp_path, capsys):
    """Contracting the fitted pair, the figure's run 5 % below the critical rate used
    to go on past its stage, until element 1 left the range its data cover (e = -0.16
    mm at -14.403 mm/s, 27156fc: the figure was skipped). A stage run now stops a
    little after its winner has entered its new phase (`stage_run`), so the runs stay
    inside the data and the figure is drawn; the rates are the same."""
    scene = DATA / "cyclic_pair.yaml"
    assert main(["critical", str(scene), "--direction", "contract", "--json", "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert len(doc["critical_rates"]) == 1 and abs(doc["critical_rates"][0] + 15.1611) < 1e-4
    assert "no figure" not in captured.err and Path(doc["files"]["figure"]).is_file()
