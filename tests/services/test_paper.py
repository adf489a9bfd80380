"""`railsweep paper`: the paper's figures, tables and findings recomputed through the run path."""

from __future__ import annotations

import csv
import io
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from matplotlib.image import imread

from services.paper.figures import PAPER_DPI, PAPER_FIGSIZE_IN
from services.paper.findings import decay_findings, noise_findings, receptance_findings
from services.paper.report import table2_rows
from services.paper.studies import labelled_variants, paper_studies
from services.results.series import VariantSeries

ROOT = Path(__file__).resolve().parents[2]
COUNT = 400  # frequencies per variant: enough to resolve the bending peaks near 1.6-1.9 kHz


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("paper")
    out = base / "paper"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAILSWEEP_ARCHIVE": str(base / "archive")}
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "paper", "--out", str(out), "--count", str(COUNT),
         "--workers", "2", "--listen", f"tcp/127.0.0.1:{free_port()}", "--quiet"],
        capture_output=True, text=True, timeout=280, env=env, cwd=ROOT, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"report: {out / 'report.md'}" in proc.stdout
    return out


@pytest.mark.slow
@pytest.mark.parametrize("figure", ["fig3", "fig4", "fig6", "fig7", "fig8", "fig9", "fig10"])
def test_each_figure_has_a_png_and_its_data(paper_dir: Path, figure: str) -> None:
    png = (paper_dir / f"{figure}.png").read_bytes()
    height, width = imread(io.BytesIO(png), format="png").shape[:2]
    assert (width, height) == (PAPER_FIGSIZE_IN[0] * PAPER_DPI,
                               PAPER_FIGSIZE_IN[1] * PAPER_DPI)
    assert len(png) > 50_000
    with (paper_dir / f"{figure}.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "frequency_hz" and len(rows) == COUNT + 1
    assert float(rows[1][0]) == pytest.approx(50.0) and float(rows[-1][0]) == pytest.approx(3000.0)


@pytest.mark.slow
def test_tables_1_and_2_are_written(paper_dir: Path) -> None:
    with (paper_dir / "table1.csv").open() as f:
        table1 = list(csv.DictReader(f))
    assert [float(r["paper_hz"]) for r in table1][:2] == [247.0, 342.0] and len(table1) == 14
    assert all(abs(float(r["nearest_diff_percent"])) < 5 for r in table1)
    with (paper_dir / "table2.csv").open() as f:
        table2 = list(csv.reader(f))
    assert len(table2) == 7  # header + six cases
    for row in table2[1:]:
        assert float(row[5]) == pytest.approx(14.0, rel=0.02)  # same mass per length, bottom
        assert float(row[10]) == pytest.approx(6.0, rel=0.04)  # and upper


@pytest.mark.slow
def test_report_states_every_finding_and_they_hold(paper_dir: Path) -> None:
    report = (paper_dir / "report.md").read_text()
    for claim in ("80 Hz", "pinned-pinned peak", "20 dB/m around 300 Hz", "600-1100 Hz",
                  "Upper-bar energy above the rail", "Bottom-bar energy far above",
                  "Rigid-body motion dominates", "Absorber length", "Bottom-bar cross-section",
                  "Upper-bar cross-section", "1580 and 1859 Hz", "Table 1",
                  "rail-radiated noise"):
        assert claim in report, claim
    held = re.search(r"Findings of the paper: (\d+) of (\d+) hold", report)
    assert held is not None
    assert held.group(1) == held.group(2), [line for line in report.splitlines()
                                            if "| **no** |" in line]
    assert "## Table 2" in report and "## Estimated rail-noise reduction" in report


def test_report_cites_only_files_in_the_repository(paper_dir: Path) -> None:
    report = (paper_dir / "report.md").read_text()
    cited = set(re.findall(r"[\w./-]+\.(?:md|py|json)\b", report)) - {"report.md"}
    root = Path(__file__).resolve().parents[2]
    assert cited, "the report should say where its parameters come from"
    assert [c for c in cited if not (root / c).is_file()] == []


@pytest.mark.slow
def test_every_study_went_through_the_archive(paper_dir: Path) -> None:
    studies = paper_dir / "studies"
    for study in paper_studies(COUNT):
        name = study.document["name"]
        assert (studies / f"{name}.json").stat().st_size > 0
        assert (studies / f"{name}.mcap").stat().st_size > 0


def test_paper_studies_validate_and_name_their_variants() -> None:
    from schemas.study import StudyRequest

    for study in paper_studies(50):
        variants = StudyRequest.model_validate(study.document).resolve()
        assert tuple(v.label for v in variants) == study.labels


def test_table2_sections_reproduce_the_paper_moments() -> None:
    for row in table2_rows():
        assert row[3] == pytest.approx(row[2], rel=0.2)  # I1 computed vs the paper's rounding
        assert row[8] == pytest.approx(row[7], rel=0.2)


@pytest.fixture(scope="module")
def fig3_fig4() -> tuple[list[VariantSeries], list[VariantSeries]]:
    """Figs. 3 and 4 solved in process (core.solver) into real results documents."""
    from core.solver import solve
    from schemas.results import build_results_document
    from schemas.study import StudyRequest

    out = []
    for study in paper_studies(240)[:2]:
        request = StudyRequest.model_validate(study.document)
        arrays = {}
        for v in request.resolve():
            track, z_force, transfer_z = v.to_core()
            arrays[v.index] = solve(track, v.frequency_hz, z_force=z_force,
                                    transfer_z=transfer_z).arrays()
        out.append(labelled_variants(study, build_results_document(request, arrays)))
    return out[0], out[1]


def test_findings_hold_for_the_model_and_fail_when_the_absorber_is_removed(
        fig3_fig4: tuple[list[VariantSeries], list[VariantSeries]]) -> None:
    fig3, fig4 = fig3_fig4
    assert all(f.holds for f in decay_findings(fig3, fig4))
    assert all(f.holds for f in receptance_findings(fig3, fig4))
    # "with absorber" replaced by the bare track: the absorber's effects must not be found
    no_effect3, no_effect4 = [fig3[0], fig3[0]], [fig4[0], fig4[0]]
    rises = [f for f in decay_findings(no_effect3, no_effect4) if "rises" in f.claim
             or "falls" in f.claim]
    assert len(rises) == 4 and not any(f.holds for f in rises)
    suppressed = [f for f in receptance_findings(no_effect3, no_effect4)
                  if "suppresses" in f.claim]
    assert len(suppressed) == 1 and not suppressed[0].holds


def test_noise_reduction_finding_reports_the_pinned_pinned_bands(
        fig3_fig4: tuple[list[VariantSeries], list[VariantSeries]]) -> None:
    findings, rows = noise_findings(*fig3_fig4)
    assert all(f.holds for f in findings)
    assert rows[-1][0] == "overall" and rows[-1][1] > 0 and rows[-1][2] > 0
    bands = {row[0]: row[1] for row in rows[:-1]}
    assert bands["800"] > 3.0
