"""The notebooks run top to bottom (their cells assert the figures' claims) and show
their figures.

They are committed without outputs; here they are executed in test mode (coarse grids,
BALANCE_MPC_TEST_MODE set by conftest, inherited by the kernel).
"""

import json
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_the_figure_and_whole_body_notebooks():
    """One notebook per reproduced figure, and one for the whole-body humanoid."""
    assert [p.stem.split("_")[0] for p in NOTEBOOKS] == ["fig1", "fig2", "fig3", "fig5",
                                                         "whole"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_shows_its_figure_and_is_committed_clean(path):
    """The notebook has no committed outputs, executes without error (including its
    assertions of the figure's claim), and shows at least one figure (a PNG output:
    the package's plotting leaves the kernel's inline backend alone)."""
    raw = json.loads(path.read_text())
    for cell in raw["cells"]:
        if cell["cell_type"] == "code":
            assert not cell.get("outputs") and not cell.get("execution_count")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if "image/png" in o.get("data", {})]
    assert images, f"{path.name} showed no figure"


def test_the_users_own_plots_still_show_after_the_package_plots():
    """In a notebook with the inline backend, a pyplot plot of the user's own, made
    after one of the package's figures, is still shown (the package does not switch
    the backend to Agg)."""
    from nbformat.v4 import new_code_cell, new_notebook
    nb = new_notebook(cells=[
        new_code_cell("%matplotlib inline\n"
                      "import numpy as np\n"
                      "from balance_mpc.diagrams import figures as F\n"
                      "fig = F.plot_fig1(F.Fig1(1.0, np.array([0.1, 0.2]), "
                      "{'none': np.array([2.0, 1.0])}, {'none': 0.2}))"),
        new_code_cell("import matplotlib.pyplot as plt\n"
                      "plt.plot([0, 1], [1, 0]);"),
    ])
    NotebookClient(nb, timeout=300, kernel_name="python3").execute()
    assert any("image/png" in o.get("data", {}) for o in nb.cells[1].outputs)


def test_the_readme_links_a_png_of_every_figure():
    """A reader browsing the repository sees each figure: the README links a PNG in
    notebooks/img/ for each of the paper's Figs 1, 2, 3, 4 and 5 and for the whole-body
    recovery, and every PNG it links is there."""
    root = Path(__file__).parent.parent
    readme = (root / "README.md").read_text()
    linked = re.findall(r"\]\((notebooks/img/[^)]+\.png)\)", readme)
    for path in linked:
        assert (root / path).read_bytes()[:4] == b"\x89PNG", path
    names = {Path(p).name for p in linked}
    for stem in ("fig1_", "fig2_", "fig3_", "fig4_", "fig5_", "whole_body_"):
        assert any(n.startswith(stem) for n in names), stem
