"""The Aeroprobe PCF reader: conversions, malformed files (line and field named), real files."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tusk.atmosphere import TORR_PA, air_density_kgm3
from tusk.calibration import PcfFormatError, PcfWarning, read_pcf

HEADER = """FileType=PCF
NHL=14
Date=03/12/19\t14:13:44
Facility=APL
Serial=T-1
Customer=NASA
NP=6
Mach=0.050000
Calibration=1:1
CalPts={cal}
TstPts={tst}
PortNumbering=AP Standard
Units=Torr C m/s kg/m^3 deg mm
Theta[deg]\tPhi[deg]\tP1[Torr]\tP2[Torr]\tP3[Torr]\tP4[Torr]\tP5[Torr]\tP6[Torr]\tPt[Torr]\tPs[Abs,Torr]\tTs[C]\t
"""


def row(theta, phi, k=0):
    # P1..P6, Pt, Ps, Ts: distinct numbers so the port order can be checked
    return (
        f"{theta:7.3f}\t{phi:8.3f}\t{1.0 + k:9.5f}\t{0.2:9.5f}\t{0.3:9.5f}\t{0.4:9.5f}\t"
        f"{0.5:9.5f}\t{0.06:9.5f}\t{0.98:9.5f}\t{711.34:9.5f}\t{23.0:6.2f}\t"
    )


def write_pcf(path, n_cal=4, n_tst=3, rows=None, **header):
    rows = rows if rows is not None else [row(5.0 * i, 30.0 * i, i) for i in range(n_cal + n_tst)]
    text = HEADER.format(cal=header.get("cal", n_cal), tst=header.get("tst", n_tst))
    path.write_text(text + "\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_reads_and_converts(tmp_path):
    pcf = read_pcf(write_pcf(tmp_path / "a.pcf"))
    assert len(pcf.calibration) == 4 and len(pcf.test) == 3
    assert pcf.mach == 0.05 and pcf.serial == "T-1" and pcf.missing_test_rows == 0
    cal = pcf.calibration
    np.testing.assert_allclose(cal.pressures_pa[1], np.array([2.0, 0.2, 0.3, 0.4, 0.5]) * TORR_PA)
    np.testing.assert_allclose(cal.q_pa, 0.98 * TORR_PA)
    np.testing.assert_allclose(cal.rho_kgm3, air_density_kgm3(711.34 * TORR_PA, 23.0))
    # row 2: theta 5, phi 30 -> alpha = atan(tan 5 cos 30), beta = atan(tan 5 sin 30)
    t = np.tan(np.radians(5.0))
    assert cal.alpha_deg[1] == pytest.approx(np.degrees(np.arctan(t * np.cos(np.radians(30)))))
    assert cal.beta_deg[1] == pytest.approx(np.degrees(np.arctan(t * np.sin(np.radians(30)))))
    assert pcf.test.lines.tolist() == [19, 20, 21]


def set_field(rows, index, column, value):
    cells = rows[index].split("\t")
    cells[column] = value
    return rows[:index] + ["\t".join(cells)] + rows[index + 1 :]


@pytest.mark.parametrize(
    "mutate, line, field",
    [
        (lambda r: set_field(r, 2, 2, "1.0x000"), 17, "P1"),
        (lambda r: r[:5] + ["\t".join(r[5].split("\t")[:8])] + r[6:], 20, None),
        (lambda r: set_field(r, 1, 9, "-711.34"), 16, "Ps"),
        (lambda r: set_field(r, 3, 1, "nan"), 18, "Phi"),
    ],
    ids=["non-numeric", "short-row", "negative-static", "not-finite"],
)
def test_malformed_row_names_line_and_field(tmp_path, mutate, line, field):
    rows = [row(5.0 * i, 30.0 * i, i) for i in range(7)]
    path = write_pcf(tmp_path / "bad.pcf", rows=mutate(rows))
    with pytest.raises(PcfFormatError) as info:
        read_pcf(path)
    err = info.value
    assert err.line == line and err.field == field
    assert f"line {line}" in str(err) and "bad.pcf" in str(err)
    if field:
        assert f"field '{field}'" in str(err)


def test_malformed_header_names_field(tmp_path):
    path = write_pcf(tmp_path / "h.pcf", cal="four")
    with pytest.raises(
        PcfFormatError, match=r"line 10, field 'CalPts': CalPts='four' is not a whole number"
    ):
        read_pcf(path)
    text = (tmp_path / "h.pcf").read_text().replace("TstPts=3\n", "")
    (tmp_path / "m.pcf").write_text(text)
    with pytest.raises(PcfFormatError, match="header key 'TstPts' is missing"):
        read_pcf(tmp_path / "m.pcf")


def test_wrong_columns_are_named(tmp_path):
    path = write_pcf(tmp_path / "c.pcf")
    path.write_text(path.read_text().replace("P6[Torr]", "P7[Torr]"))
    with pytest.raises(PcfFormatError, match=r"line 14: columns are .*P7"):
        read_pcf(path)


def test_one_missing_test_row_is_accepted_with_a_warning(tmp_path):
    path = write_pcf(
        tmp_path / "short.pcf", rows=[row(1.0 * i, 0.0) for i in range(6)], cal=4, tst=3
    )
    with pytest.warns(PcfWarning, match="one fewer than TstPts=3"):
        pcf = read_pcf(path)
    assert len(pcf.test) == 2 and pcf.missing_test_rows == 1


def test_truncated_or_overlong_files_fail(tmp_path):
    path = write_pcf(tmp_path / "t.pcf", rows=[row(1.0 * i, 0.0) for i in range(5)], cal=4, tst=3)
    with pytest.raises(PcfFormatError, match="5 data rows, but CalPts=4 \\+ TstPts=3 = 7"):
        read_pcf(path)
    path = write_pcf(tmp_path / "o.pcf", rows=[row(1.0 * i, 0.0) for i in range(9)], cal=4, tst=3)
    with pytest.raises(PcfFormatError, match="line 22: 9 data rows, more than"):
        read_pcf(path)


def test_not_a_pcf_file(tmp_path):
    path = tmp_path / "x.pcf"
    path.write_text("hello\nworld\n")
    with pytest.raises(PcfFormatError, match="line 1"):
        read_pcf(path)
    with pytest.raises(PcfFormatError, match="file not found"):
        read_pcf(tmp_path / "missing.pcf")


def test_every_real_file_reads(aeroprobe_dir):
    files = sorted(aeroprobe_dir.glob("*.pcf"))
    assert len(files) == 34
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for path in files:
            pcf = read_pcf(path)
            assert len(pcf.calibration) == int(pcf.header["CalPts"]) == 490
            assert len(pcf.test) == int(pcf.header["TstPts"]) - pcf.missing_test_rows
            for pts in (pcf.calibration, pcf.test):
                assert pts.pressures_pa.shape == (len(pts), 5)
                assert np.all((pts.rho_kgm3 > 1.0) & (pts.rho_kgm3 < 1.3))
                assert np.all(np.hypot(pts.alpha_deg, pts.beta_deg) < 21.0)
                # the centre port sits near total pressure at zero angle
                zero = pts.theta_deg < 0.01
                if zero.any():
                    assert np.allclose(pts.pressures_pa[zero, 0], pts.q_pa[zero], rtol=0.02)
    assert sum(isinstance(w.message, PcfWarning) for w in caught) == sum(
        read_pcf(p).missing_test_rows for p in files
    )


@pytest.mark.slow
def test_real_probe_nn_is_no_worse_than_the_polynomial(aeroprobe_dir):
    """Issue 3's comparison on one real probe (the full table: benchmarks/pcf_accuracy.py)."""
    from tusk.calibration.study import score_pcf

    path = aeroprobe_dir / "16328-1_M050.pcf"
    _, nn = score_pcf(path, "nn", seed=0)
    _, poly = score_pcf(path, "polynomial", seed=0)
    for key in ("alpha_rms_deg", "beta_rms_deg", "q_rms_pct"):
        assert nn[key] <= poly[key], (key, nn, poly)
    # the baseline is at the bar REFERENCES.md quotes for a TY reduction (about 0.04 deg)
    assert poly["alpha_rms_deg"] < 0.05 and poly["beta_rms_deg"] < 0.05
    assert nn["n_invalid"] == 0 and nn["n"] == 95
