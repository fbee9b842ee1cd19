"""The suite's own setup (tests/conftest.py) cleans up after itself."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parent.parent


def test_a_test_run_leaves_no_cache_folder_behind(tmp_path):
    """The stand-in Drake cache that conftest.py makes in the temp folder is removed when
    the run ends, so repeated runs do not fill /tmp."""
    temp = tmp_path / "tmp"
    temp.mkdir()
    env = dict(os.environ, TMPDIR=str(temp))
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
         "tests/models/test_quintic.py"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "passed" in result.stdout
    assert sorted(p.name for p in temp.iterdir()) == []
