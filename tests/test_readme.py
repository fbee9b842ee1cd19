"""The README's promises: its example runs, its commands are what CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).parent.parent
README = (ROOT / "README.md").read_text()


def test_readme_example_runs(capsys):
    """The 'balance controller in your own Diagram' example executes as written: the
    humanoid, pushed by the Fig 4 push through AddWholeBodyBalanceController, stands
    (the trunk frame above 0.6 m), and the example prints the steps it took, a right
    step forward first, as many lines as StepsTaken lists."""
    code = re.findall(r"```python\n(.*?)```", README, re.S)[0]
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    plant, stack, simulator = scope["plant"], scope["stack"], scope["simulator"]
    root = simulator.get_context()
    trunk = plant.GetBodyByName("trunk").EvalPoseInWorld(plant.GetMyContextFromRoot(root))
    assert trunk.translation()[2] > 0.6
    steps = scope["StepsTaken"](stack.plan_logger.FindRecords(root))
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(steps) >= 1 and len(lines) == len(steps)
    assert lines[0].startswith("right foot") and steps[0].position_m > 0.1


def test_ci_runs_the_readme_test_command():
    """.ci/run calls the README's test command verbatim."""
    commands = re.findall(r"```sh\n(.*?)```", README, re.S)[0].strip().splitlines()
    assert len(commands) == 2
    assert commands[1] in (ROOT / ".ci" / "run").read_text()
