"""The recovery map on a Dask cluster (the map-cluster extra): the same files."""

import os

import pytest

from balance_mpc.diagrams import cli
from balance_mpc.diagrams.map_spec import default_map_spec_path, load_map_spec
from balance_mpc.diagrams.recovery_map import run_map

pytestmark = pytest.mark.cluster

CI_SPEC = os.path.join(os.path.dirname(default_map_spec_path()), "ci_reduced.yaml")


def test_dask_local_cluster_gives_the_local_engine_files(tmp_path):
    """The CI map run on a Dask LocalCluster of two worker processes writes rows.csv,
    rows.json and thresholds.json byte-identical to the local engine's."""
    spec = load_map_spec(CI_SPEC)
    run_map(spec, output_dir=str(tmp_path / "local"), workers=1, progress=None)
    dask = run_map(spec, output_dir=str(tmp_path / "dask"), workers=2, engine="dask",
                   progress=None)
    assert dask.engine == "dask" and len(dask.rows) == 4
    for name in ("rows.csv", "rows.json", "thresholds.json"):
        assert (tmp_path / "local" / name).read_bytes() == \
            (tmp_path / "dask" / name).read_bytes()


def test_map_command_runs_on_the_dask_engine(tmp_path):
    """`balance-mpc map --engine dask` writes the map's files."""
    out = tmp_path / "map"
    assert cli.main(["map", "--out", str(out), "--spec", CI_SPEC, "--workers", "2",
                     "--engine", "dask", "--quiet"]) == 0
    assert (out / "thresholds.json").is_file() and (out / "map.png").is_file()
