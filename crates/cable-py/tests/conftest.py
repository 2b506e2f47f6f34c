import os
import sys

import numpy as np
import pytest

# the reference implementations next to the tests
sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture
def rng():
    return np.random.default_rng(20140501)


# The repository root (the tests run from the source tree) and its data files.
REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


def find_cable_cli():
    """The `cable-cli` binary to compare against: $CABLE_CLI, else the newest of
    target/{debug,release}/cable-cli under $CARGO_TARGET_DIR and the repository's
    target/ (scripts/test.sh runs `cargo test --workspace` first, which builds
    target/debug/cable-cli); None when there is none."""
    env = os.environ.get("CABLE_CLI")
    if env:
        return env if os.path.exists(env) else None
    dirs = [os.environ.get("CARGO_TARGET_DIR"), os.path.join(REPO, "target")]
    found = [
        os.path.join(d, p, "cable-cli")
        for d in dirs
        if d
        for p in ("debug", "release")
        if os.path.exists(os.path.join(d, p, "cable-cli"))
    ]
    return max(found, key=os.path.getmtime) if found else None


@pytest.fixture(scope="session")
def cable_cli():
    path = find_cable_cli()
    if path is None:
        pytest.skip("no cable-cli binary (build it with `cargo build -p cable-cli` or set CABLE_CLI)")
    return path
