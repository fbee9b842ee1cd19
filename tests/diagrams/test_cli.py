"""The command line, used as a user would: files written, verdicts, exit codes."""

import json
import os
import re
import subprocess
import sys


from balance_mpc.diagrams import cli
from balance_mpc.diagrams.cli import main
from balance_mpc.diagrams.scenario import load_scenario


def test_push_writes_its_outputs(tmp_path, allow_meshcat):
    """`balance-mpc push --out DIR` (the main job: the Fig 4 push on the whole-body
    humanoid) recovers, exits 0, and writes summary.json (recovered, fall_time_s,
    steps with touch-down times and lengths, real_time_factor), verdict.txt, log.csv, recovery.png and a
    self-contained replay.html."""
    out = tmp_path / "out"
    assert main(["push", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["model"] == "whole_body"
    # The planner's own, tighter bounds are recorded beside the plant's.
    planner, plant = s["planner_body"], s["scenario_used"]["body"]
    assert planner["theta_max_rad"] < plant["theta_max_rad"]
    assert planner["hip_torque_max_Nm"] < plant["hip_torque_max_Nm"]
    assert s["recovered"] is True and s["fall_time_s"] is None
    assert s["steps"] and {"touchdown_time_s", "length_m"} <= set(s["steps"][0])
    assert s["real_time_factor"] > 0
    assert 0 <= s["tracking"]["cop_rms_error_m"] < 0.268  # within a foot length
    assert 0 <= s["tracking"]["com_rms_error_m"] < 0.05
    assert (out / "verdict.txt").read_text().startswith("recovered")
    header = (out / "log.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,com_x_m") and len((out / "log.csv").read_text()) > 1000
    assert (out / "recovery.png").read_bytes()[:4] == b"\x89PNG"
    html = (out / "replay.html").read_text()
    assert "<html" in html.lower() and "meshcat" in html.lower()
    assert len(html) > 100_000  # the meshcat client and the recorded animation inline


def test_fall_exits_nonzero_with_the_message(tmp_path, capsys, allow_meshcat):
    """A push far too large (4 m g for 0.1 s) ends in a reported fall and exit 1."""
    code = main(["push", "--out", str(tmp_path), "--magnitude", "4",
                 "--push-duration", "0.1", "--quiet"])
    assert code == 1
    assert "fell at t = " in capsys.readouterr().out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["recovered"] is False and s["fall_time_s"] > 0.1


def test_without_meshcat_the_replay_is_skipped_not_fatal(tmp_path):
    """With Drake's network (so Meshcat) denied, the job still runs and says why the
    replay is missing in summary.json."""
    assert os.environ["DRAKE_ALLOW_NETWORK"] == "none"
    # A replay from an earlier run into the same folder is not left to be mistaken
    # for this run's.
    (tmp_path / "replay.html").write_text("<html>an earlier run</html>")
    assert main(["push", "--out", str(tmp_path), "--quiet", "--model", "reduced",
                 "--duration", "1.5"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["replay"].startswith("skipped") and not (tmp_path / "replay.html").exists()


def test_bad_scenario_names_the_key(tmp_path, capsys):
    """A scenario with an unknown key, a wrong type or a negative duration is refused
    with exit 2 and a message naming the key."""
    for text, key in (("pushh: {}\n", "pushh"), ("duration_s: abc\n", "duration_s"),
                      ("push: {duration_s: -0.1}\n", "duration_s")):
        f = tmp_path / "bad.yaml"
        f.write_text(text)
        assert main(["push", "--out", str(tmp_path / "o"), "--scenario", str(f),
                     "--quiet"]) == 2
        assert key in capsys.readouterr().err


def test_the_model_comes_from_the_flag_then_the_scenario_file(tmp_path):
    """--model wins; without it a scenario file's `model:` key is used; the shipped
    fig4.yaml runs the whole-body humanoid like the bare command."""
    f = tmp_path / "reduced.yaml"
    f.write_text("model: reduced\nduration_s: 1.0\n")
    for argv, model in ((["--scenario", str(f)], "reduced"),
                        (["--scenario", str(f), "--model", "whole_body"], "whole_body"),
                        (["--model", "reduced", "--duration", "1.0"], "reduced")):
        out = tmp_path / f"o_{len(argv)}_{model}"
        main(["push", "--out", str(out), "--quiet", "--duration", "1.0"] + argv)
        assert json.loads((out / "summary.json").read_text())["model"] == model, argv
    shipped = load_scenario(os.path.join(os.path.dirname(cli.__file__), "scenarios",
                                         "fig4.yaml"))
    assert shipped.model == "whole_body"


def test_console_script_is_installed(tmp_path):
    """The `python -m balance_mpc.diagrams` entry point runs (as the console script
    does) and shows its help."""
    r = subprocess.run([sys.executable, "-m", "balance_mpc.diagrams", "--help"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "push" in r.stdout and "figures" in r.stdout


def test_humanoid_replay_option(tmp_path, allow_meshcat):
    """`push --humanoid-replay` also shows the reduced model's motion on the humanoid
    through the IK (the paper's Fig 4): fig4_snapshots.png and humanoid_replay.html."""
    assert main(["push", "--out", str(tmp_path), "--quiet", "--humanoid-replay",
                 "--duration", "1.5"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["model"] == "reduced"  # the IK replay shows the reduced model's motion
    assert s["humanoid_replay"] == "fig4_snapshots.png, humanoid_replay.html"
    assert (tmp_path / "fig4_snapshots.png").read_bytes()[:4] == b"\x89PNG"
    assert "meshcat" in (tmp_path / "humanoid_replay.html").read_text().lower()


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("balance-mpc: error: ")
    return lines[0]


def test_an_out_that_is_a_file_or_under_one_is_an_input_error(tmp_path, capsys):
    """`--out` naming a file, or a path under a file, exits 2 (not 1, a fall) with one
    line naming --out and the problem, before any simulation, for both commands."""
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    for command, out, problem in (("push", a_file, "is a file"),
                                  ("push", a_file / "sub", "lies under a file"),
                                  ("figures", a_file, "is a file")):
        assert main([command, "--out", str(out)] + (["--quiet"] if command == "push"
                                                     else [])) == 2
        line = _error_line(capsys)
        assert "--out" in line and problem in line and str(out) in line


def test_a_scenario_file_that_is_not_utf8_is_an_input_error(tmp_path, capsys):
    """A scenario file in Latin-1 exits 2 with one line naming the file and saying it
    is not UTF-8."""
    f = tmp_path / "latin1.yaml"
    f.write_bytes("name: caf\u00e9\n".encode("latin-1"))
    assert main(["push", "--out", str(tmp_path / "o"), "--scenario", str(f),
                 "--quiet"]) == 2
    line = _error_line(capsys)
    assert str(f) in line and "not UTF-8" in line


def test_meshcat_denied_is_an_input_error(tmp_path, capsys):
    """`--meshcat` with Drake's network use denied (DRAKE_ALLOW_NETWORK=none) exits 2
    with one line naming --meshcat and why."""
    assert os.environ["DRAKE_ALLOW_NETWORK"] == "none"
    assert main(["push", "--out", str(tmp_path), "--model", "reduced", "--meshcat",
                 "--quiet", "--duration", "0.2"]) == 2
    line = _error_line(capsys)
    assert "--meshcat" in line and "DRAKE_ALLOW_NETWORK" in line


def test_numbers_in_yaml_12_form_are_read_as_numbers(tmp_path, capsys):
    """`1e6`, `5e-2`, `1.0e0` (numbers to YAML 1.2 and to Drake's loader, strings to
    PyYAML's YAML 1.1) are read as those numbers; a non-finite rest speed (`.inf`) is
    refused with exit 2 and one line naming the key and the allowed range."""
    sc = load_scenario(data="duration_s: 1e6\npush: {duration_s: 5e-2, "
                            "magnitude_body_weights: 1.0e0}\nrest_speed_mps: +2E-2\n")
    assert sc.duration_s == 1e6 and sc.push.duration_s == 0.05
    assert sc.push.magnitude_body_weights == 1.0 and sc.rest_speed_mps == 0.02
    for text in ("rest_speed_mps: .inf\n", "rest_speed_mps: -.inf\n"):
        f = tmp_path / "inf.yaml"
        f.write_text(text)
        assert main(["push", "--out", str(tmp_path / "o"), "--scenario", str(f),
                     "--quiet"]) == 2
        line = _error_line(capsys)
        assert "rest_speed_mps" in line and "a finite number > 0" in line


def test_a_push_too_short_for_the_plant_is_an_input_error(tmp_path, capsys):
    """A 1e-7 s push ends: on the reduced model (a variable-step integrator) it runs
    and is recovered (exit 0); on the whole-body humanoid, shorter than its plant's
    2 ms step, it is refused with exit 2 and one line naming push.duration_s and the
    least allowed."""
    assert main(["push", "--out", str(tmp_path / "r"), "--model", "reduced",
                 "--push-duration", "1e-7", "--duration", "0.5", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["push", "--out", str(tmp_path / "w"), "--push-duration", "1e-7",
                 "--quiet"]) == 2
    line = _error_line(capsys)
    assert "push.duration_s" in line and "at least the plant's time step, 0.002 s" in line


def test_an_absurd_push_on_the_reduced_model_is_a_reported_fall(tmp_path, capsys):
    """A push of 1e9 N (1.34e6 m g) for 0.05 s on the reduced model is a fall reported
    as such (exit 1, the verdict on stdout, summary.json written), with no traceback:
    the CoM leaves the legs' reach within a millisecond of the push."""
    magnitude = 1e9 / (76.0 * 9.81)
    assert main(["push", "--out", str(tmp_path), "--model", "reduced", "--magnitude",
                 f"{magnitude:.6g}", "--quiet"]) == 1
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    assert "fell at t = 0.10" in out.out and "reach of the legs" in out.out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["recovered"] is False and 0.1 <= s["fall_time_s"] < 0.101


def test_help_shows_every_default(capsys):
    """`push --help` gives a default for every option, and says that alpha3's, 200, is
    the paper's Table I value, and why the README's examples use 300 (Fig 1)."""
    try:
        main(["push", "--help"])
    except SystemExit as e:
        assert e.code == 0
    text = capsys.readouterr().out
    options = text[text.index("options:"):]
    chunks = [c for c in re.split(r"\n  (?=-)", options)[1:]]
    names = [c.split()[0].rstrip(",") for c in chunks]
    assert {"--magnitude", "--push-duration", "--direction", "--alpha3",
            "--duration", "--model", "--scenario"} <= set(names)
    for name, chunk in zip(names, chunks):
        if name not in ("-h", "--out"):
            assert "default" in chunk, chunk
    alpha3 = " ".join(chunks[names.index("--alpha3")].split())
    assert "default 200" in alpha3 and "Table I" in alpha3
    assert "300" in alpha3 and "Fig 1" in alpha3
    flat = " ".join(text.split())
    assert "default 1.5" in flat and "default 0.05" in flat


def test_version_is_the_installed_distributions(capsys):
    """`balance-mpc --version` prints the version pyproject.toml declares (the
    installed metadata), so a user can say which API they have."""
    import tomllib
    from pathlib import Path
    declared = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())[
        "project"]["version"]
    try:
        main(["--version"])
    except SystemExit as e:
        assert e.code == 0
    assert capsys.readouterr().out.split() == ["balance-mpc", declared]

