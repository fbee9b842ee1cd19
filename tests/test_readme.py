"""The README's promises: its example runs, its commands are what CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).parent.parent
README = (ROOT / "README.md").read_text()


def test_readme_example_runs():
    """The 'planner in your own Diagram' example executes as written, and the pushed
    body (0.5 m/s) ends at rest."""
    code = re.findall(r"```python\n(.*?)```", README, re.S)[0]
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    plant, planner, simulator = scope["plant"], scope["planner"], scope["simulator"]
    root = simulator.get_context()
    com = plant.get_com_state_output_port().Eval(plant.GetMyContextFromRoot(root))
    assert abs(com[1]) < 0.05
    feet = scope["feet"].get_feet_state_output_port().Eval(
        scope["feet"].GetMyContextFromRoot(root))
    assert feet[3] == 1.0 and feet[7] == 1.0 and max(feet[0], feet[4]) > 0.05  # stepped
    assert planner.GetPlan(planner.GetMyContextFromRoot(root)).status == "ok"


def test_ci_runs_the_readme_test_command():
    """.ci/run calls the README's test command verbatim."""
    commands = re.findall(r"```sh\n(.*?)```", README, re.S)[0].strip().splitlines()
    assert len(commands) == 2
    assert commands[1] in (ROOT / ".ci" / "run").read_text()
