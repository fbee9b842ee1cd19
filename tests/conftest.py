"""Suite-wide test setup: Drake's networking is denied for every test.

With DRAKE_ALLOW_NETWORK=none, Drake's default PackageMap (so every Parser) refuses to
be built unless the remote package `drake_models` is already in Drake's download cache.
A private cache holding an empty stand-in for it lets a Parser be built and leaves every
file of drake_models missing: a test that passes needs neither the network nor
drake_models. Drake names a cached package `<sha256>-<sha256 of strip_prefix>` (1.51 to
1.58) and used `<sha256>` before; the stand-in has both names.

The variables are set in os.environ at configure time, so subprocesses (notebook
kernels, the CLI) inherit them. Slow work is shrunk by BALANCE_MPC_TEST_MODE=1 (read by
balance_mpc.diagrams.figures.test_mode), never skipped.
"""

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import pydrake


def deny_drake_network(cache_dir: Path) -> None:
    """Sets DRAKE_ALLOW_NETWORK=none with a stand-in drake_models cache in cache_dir."""
    remote = json.loads((Path(pydrake.getDrakePath()) / "multibody" / "parsing"
                         / "drake_models.json").read_text())
    prefix_sha256 = hashlib.sha256(remote.get("strip_prefix", "").encode()).hexdigest()
    for name in (remote["sha256"], f"{remote['sha256']}-{prefix_sha256}"):
        (cache_dir / "drake" / "package_map" / name).mkdir(parents=True, exist_ok=True)
    os.environ["DRAKE_ALLOW_NETWORK"] = "none"
    os.environ["XDG_CACHE_HOME"] = str(cache_dir)
    os.environ.pop("TEST_TMPDIR", None)


_CACHE_DIRS = []


def pytest_configure(config):
    cache_dir = Path(tempfile.mkdtemp(prefix="balance_mpc_drake_cache_"))
    _CACHE_DIRS.append(cache_dir)
    deny_drake_network(cache_dir)
    os.environ.setdefault("BALANCE_MPC_TEST_MODE", "1")
    os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_unconfigure(config):
    """Removes the stand-in cache: a test run leaves nothing in the temp folder."""
    while _CACHE_DIRS:
        shutil.rmtree(_CACHE_DIRS.pop(), ignore_errors=True)


import pytest  # noqa: E402


@pytest.fixture
def allow_meshcat(monkeypatch):
    """Allows Drake's Meshcat (a localhost server) and nothing else of the network:
    DRAKE_ALLOW_NETWORK lists allowed components; package downloads stay denied."""
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "meshcat")
