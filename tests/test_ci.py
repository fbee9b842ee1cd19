"""CI's own bookkeeping (.ci/steps.sh, sourced by .ci/run): a failing step fails the run."""

import subprocess
from pathlib import Path

import pytest

STEPS = Path(__file__).parent.parent / ".ci" / "steps.sh"


def run_steps(script: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", f"set -uo pipefail; source {STEPS}; {script}"],
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("steps", [
    "ci_step suite false; ci_step browser true",    # the suite fails, the last step passes
    "ci_step suite true; ci_step browser false",
    "ci_step suite bash -c 'true && exit 3'",       # a failing command after an && chain
    "ci_step suite bash -c 'exit 5'",               # pytest's 'no tests collected'
])
def test_any_failing_step_fails_the_run(steps):
    """The run exits non-zero when any step fails, whatever comes after it, and names
    the step that failed."""
    result = run_steps(f"{steps}; ci_finish")
    assert result.returncode == 1, result.stdout
    assert "FAILED: suite" in result.stdout or "FAILED: browser" in result.stdout


def test_passing_steps_pass_and_no_step_fails():
    """All steps passing exits 0; a run in which no step ran exits 1."""
    assert run_steps("ci_step a true; ci_step b true; ci_finish").returncode == 0
    assert run_steps("ci_finish").returncode == 1


def test_ci_runs_every_step_through_the_bookkeeping():
    """.ci/run sources steps.sh, runs the README command and the browser tests as steps
    (never inside `( ... ) || x`, where a subshell's status is its last command's) and
    ends with ci_finish."""
    text = (STEPS.parent / "run").read_text()
    assert "source .ci/steps.sh" in text
    assert ") ||" not in text
    assert "ci_step \"python$v: the README's test command\"" in text
    assert text.rstrip().endswith("ci_finish")
    # Once without -e, so that the files the wheel must ship are proven to be in it.
    assert "pip install -q '.[test]'" in text and "installed without -e" in text
    assert 'ci_step "python$v: mypy" typecheck' in text
