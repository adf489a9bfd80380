"""Reading measured decay rates from the CSV an EN 15461 report gives."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.design.measured import MeasuredFileError, parse_measured_csv, read_measured_csv

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("text", [
    "band_hz,decay_db_per_m\n250,8.1\n315,6.0\n400,3.9\n",
    "# EN 15461 report, track 3\n250;8.1\n315;6.0\n\n400;3.9\n",
    "Frequency (Hz)\tDecay rate (dB/m)\n250\t8.1\n315\t6.0\n400\t3.9",
    " 250 , 8.1 \n 315 , 6.0 \n 400 , 3.9 \n",
], ids=["header", "semicolons-comment", "tabs", "spaces"])
def test_the_usual_forms_read_the_same(text: str) -> None:
    assert parse_measured_csv(text) == {"decay_rate_en15461": {
        "third_octave_hz": [250.0, 315.0, 400.0], "db_per_m": [8.1, 6.0, 3.9]}}


@pytest.mark.parametrize("text, says", [
    ("", "no data lines"),
    ("band,decay\n", "a header but no data"),
    ("250,8.1\n315,abc\n", "line 2: expected two numbers"),
    ("250,8.1,3\n", "line 1: expected two columns"),
    ("250\n", "line 1: expected two columns"),
])
def test_bad_files_name_the_line(text: str, says: str) -> None:
    with pytest.raises(MeasuredFileError, match=says):
        parse_measured_csv(text)


def test_the_example_file_reads(tmp_path: Path) -> None:
    doc = read_measured_csv(EXAMPLES / "calibrate-measured.csv")
    assert len(doc["decay_rate_en15461"]["third_octave_hz"]) == \
        len(doc["decay_rate_en15461"]["db_per_m"]) >= 5
    with pytest.raises(MeasuredFileError, match="cannot read"):
        read_measured_csv(tmp_path / "absent.csv")
