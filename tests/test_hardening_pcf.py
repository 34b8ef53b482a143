"""PCF files the study cannot use are refused naming the file, the line or the header field:
too few calibration points, no test points, a non-numeric Mach, digit separators, a point
without port spread (the file line, not a data-row index, and no Python option in the fix)."""

from __future__ import annotations

import numpy as np
import pytest

from tusk import cli
from tusk.calibration import PcfFormatError, read_pcf
from tusk.calibration.study import read_scorable

HEADER = (
    "FileType=PCF\nNHL=9\nSerial=test-1\nNP=6\nMach={mach}\nCalPts={cal}\nTstPts={tst}\n"
    "Units=Torr C m/s kg/m^3 deg mm\n"
    "Theta[deg]\tPhi[deg]\tP1[Torr]\tP2[Torr]\tP3[Torr]\tP4[Torr]\tP5[Torr]\tP6[Torr]\t"
    "Pt[Torr]\tPs[Abs,Torr]\tTs[C]\n"
)


def pcf_text(n_cal: int = 40, n_test: int = 8, *, mach="0.036", rows=None) -> str:
    rng = np.random.default_rng(0)
    lines = []
    for _ in range(n_cal + n_test):
        theta, phi = rng.uniform(0, 20), rng.uniform(-180, 180)
        a = np.radians(theta) * np.cos(np.radians(phi))
        b = np.radians(theta) * np.sin(np.radians(phi))
        p1 = 0.67 * (1 - 0.5 * (a * a + b * b))
        p = [
            p1,
            0.3 + 0.5 * a,
            0.3 - 0.5 * a,
            0.3 - 0.5 * b,
            0.3 + 0.5 * b,
            0.05,
            0.67,
            711.3,
            23.0,
        ]
        lines.append("\t".join([f"{theta:.3f}", f"{phi:.3f}", *(f"{v:.5f}" for v in p)]))
    if rows:
        for i, row in rows.items():
            lines[i] = row
    return HEADER.format(mach=mach, cal=n_cal, tst=n_test) + "\n".join(lines) + "\n"


def test_a_good_file_reads(tmp_path):
    path = tmp_path / "ok.pcf"
    path.write_text(pcf_text())
    pcf = read_scorable(path)
    assert len(pcf.calibration) == 40 and len(pcf.test) == 8 and pcf.mach == 0.036


@pytest.mark.parametrize("n_cal", [0, 1, 5, 19])
def test_too_few_calibration_points_are_refused(tmp_path, n_cal):
    path = tmp_path / "few.pcf"
    path.write_text(pcf_text(n_cal=n_cal))
    with pytest.raises(PcfFormatError, match="CalPts") as exc:
        read_scorable(path)
    assert exc.value.field == "CalPts"


def test_no_test_points_is_refused_by_the_study(tmp_path, capsys):
    path = tmp_path / "notest.pcf"
    path.write_text(pcf_text(n_test=0))
    assert len(read_pcf(path).test) == 0  # the reader takes it; the study cannot score it
    rc = cli.main(["calibrate", str(path), "--method", "polynomial", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "TstPts" in err and "nan" not in err and "Traceback" not in err


def test_a_non_numeric_mach_is_refused_naming_its_line(tmp_path):
    path = tmp_path / "mach.pcf"
    path.write_text(pcf_text(mach="fast"))
    with pytest.raises(PcfFormatError) as exc:
        read_pcf(path)
    assert exc.value.field == "Mach" and exc.value.line == 5


@pytest.mark.parametrize("cell", ["1_0", "0x1", "1d0"])
def test_a_cell_that_python_would_read_but_is_no_plain_number_is_refused(tmp_path, cell):
    text = pcf_text()
    lines = text.split("\n")
    cells = lines[11].split("\t")
    cells[2] = cell
    lines[11] = "\t".join(cells)
    path = tmp_path / "cell.pcf"
    path.write_text("\n".join(lines))
    with pytest.raises(PcfFormatError) as exc:
        read_pcf(path)
    assert exc.value.line == 12 and exc.value.field == "P1"


def test_a_point_without_port_spread_names_its_file_line_and_no_python_option(tmp_path, capsys):
    flat = "\t".join(["1.0", "0.0", *["0.50000"] * 5, "0.05", "0.67", "711.3", "23.0"])
    path = tmp_path / "flat.pcf"
    path.write_text(pcf_text(rows={3: flat}))
    with pytest.raises(PcfFormatError) as exc:
        read_pcf(path)
    assert exc.value.line == 9 + 4  # header lines, then the 4th data row
    rc = cli.main(["calibrate", str(path), "--method", "polynomial", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "line 13" in err and "on_low_dp" not in err


def test_a_utf16_pcf_is_refused(tmp_path):
    path = tmp_path / "u16.pcf"
    path.write_bytes(pcf_text().encode("utf-16"))
    with pytest.raises(PcfFormatError, match="UTF-16"):
        read_pcf(path)
