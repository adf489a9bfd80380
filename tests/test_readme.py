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
    assert all(len(v["frequency_hz"]) == 300 for v in doc["variants"])
    assert (out / "fig3-with-without.mcap").stat().st_size > 0
    assert len(list(out.glob("*.png"))) >= 5
    # one archive per run, where it printed it: no ./archive/<id>.mcap left in the working dir
    assert sorted(p.name for p in tmp_path.rglob("*.mcap")) == ["fig3-with-without.mcap"]
