"""README's set-up commands are the ones CI and users run."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S)
    assert block, "README.md must open with a bash block of the set-up commands"
    return [line for line in block.group(1).splitlines() if line.strip()]


def test_readme_opens_with_two_setup_commands():
    commands = readme_commands()
    assert len(commands) == 2
    assert "railsweep run examples/" in commands[0]
    assert "pytest" in commands[1]


def test_ci_runs_the_readme_test_command_verbatim():
    ci_lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert readme_commands()[1] in ci_lines


def test_readme_example_study_exists():
    path = re.search(r"railsweep run (\S+)", readme_commands()[0]).group(1)
    assert (ROOT / path).is_file()


def test_readme_first_command_runs_the_main_job(tmp_path):
    """The README's `railsweep run examples/... --out out`, on an ephemeral router port, in a
    scratch directory: with and without absorber, results, one archive (where it says), plots."""
    import json
    import os
    import shlex
    import socket
    import subprocess

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    run = readme_commands()[0].split("&&", 1)[1].strip()
    argv = shlex.split(run)
    import sys

    beside = Path(sys.executable).with_name(argv[0])  # this venv's entry point, PATH or not
    if beside.exists():
        argv[0] = str(beside)
    argv[argv.index("--out") + 1] = str(tmp_path / "out")
    argv[2] = str(ROOT / argv[2])
    env = dict(os.environ, RAILSWEEP_LISTEN=f"tcp/127.0.0.1:{port}", RAILSWEEP_WORKERS="2")
    env.pop("RAILSWEEP_ARCHIVE", None)
    done = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    out = tmp_path / "out"
    assert f"results: {out / 'fig3-with-without.json'}" in done.stdout
    assert f"archive: {out / 'fig3-with-without.mcap'}" in done.stdout
    doc = json.loads((out / "fig3-with-without.json").read_text())
    assert [v["parameters"]["absorber"] is None for v in doc["variants"]] == [True, False]
    study = json.loads((ROOT / readme_commands()[0].split()[-3]).read_text())
    assert all(len(v["frequency_hz"]) == study["frequencies"]["count"] for v in doc["variants"])
    assert (out / "fig3-with-without.mcap").stat().st_size > 0
    assert len(list(out.glob("*.png"))) >= 5
    # one archive per run, where it printed it: no ./archive/<id>.mcap left in the working dir
    assert sorted(p.name for p in tmp_path.rglob("*.mcap")) == ["fig3-with-without.mcap"]


def test_the_readme_example_grid_resolves_the_bars_bending_peaks():
    """Plots of the first command must not be jagged: above 1.2 kHz, where the bars' bending
    resonances are, the highest bending-energy peak on the example's grid is within 0.5 dB of
    the peak on a grid five times denser (300 points, the old default, missed it by 2 dB)."""
    import json

    import numpy as np

    from core.solver import solve
    from schemas.study import StudyRequest

    path = re.search(r"railsweep run (\S+)", readme_commands()[0]).group(1)
    variants = StudyRequest.model_validate(json.loads((ROOT / path).read_text())).resolve()
    treated = next(v for v in variants if v.parameters.absorber is not None)
    track, z_force, transfer_z = treated.to_core()
    grid = np.asarray(treated.frequency_hz)
    grid = grid[grid > 1200.0]
    fine = np.geomspace(grid[0], grid[-1], 5 * grid.size)
    coarse = solve(track, grid, z_force=z_force, transfer_z=transfer_z).arrays()
    dense = solve(track, fine, z_force=z_force, transfer_z=transfer_z).arrays()
    for key in ("energy_upper_bending", "energy_bottom_bending"):
        missed_db = 10 * np.log10(dense[key].max() / coarse[key].max())
        assert missed_db < 0.5, (key, missed_db)
