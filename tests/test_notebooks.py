"""The notebooks run top to bottom (their cells assert the figures' claims).

They are committed without outputs; here they are executed in test mode (coarse grids,
BALANCE_MPC_TEST_MODE set by conftest, inherited by the kernel).
"""

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_the_four_figure_notebooks():
    """One notebook per reproduced figure."""
    assert [p.stem.split("_")[0] for p in NOTEBOOKS] == ["fig1", "fig2", "fig3", "fig5"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_and_is_committed_clean(path):
    """The notebook has no committed outputs, and executes without error (including
    its assertions of the figure's claim)."""
    raw = json.loads(path.read_text())
    for cell in raw["cells"]:
        if cell["cell_type"] == "code":
            assert not cell.get("outputs") and not cell.get("execution_count")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
