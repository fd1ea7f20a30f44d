"""Suite-wide rules.

- ``tests/`` is on sys.path (helpers: netns_util, zenoh_util, scenario_util).
- A test marked ``netns`` needs root and ``ip netns`` (tests/netns_util.py). Where they
  are missing it is skipped with the reason, unless ``CORNET_REQUIRE_NETNS=1`` (set by
  ``.ci/run``): then it fails, so a green CI run means the multi-host tests ran.
- Hypothesis: profile "ci" (derandomized, no deadline) under CI=true, "dev" otherwise.
- BLAS single-threaded, as `cornet` itself runs it (coordinator/cli.py): the in-process
  designs and simulations of the tests use small matrices, where OpenBLAS threads only add
  hand-offs on 2 cores shared with the fleets the tests start.
"""
import functools
import os
import sys
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")          # before numpy is first imported by a test module

import pytest
from hypothesis import settings

# property tests: random on a developer's machine (new cases each run), derandomized in CI
# (`.ci/run` runs with CI=true), so a CI verdict is reproducible; no deadline anywhere (the
# machines are shared and noisy: speed lives in bench/). HYPOTHESIS_PROFILE overrides.
settings.register_profile("ci", derandomize=True, deadline=None, database=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))

sys.path.insert(0, str(Path(__file__).resolve().parent))

REQUIRE_NETNS = "CORNET_REQUIRE_NETNS"


@functools.cache
def _netns_unavailable() -> str | None:
    import netns_util
    return netns_util.unavailable()


def netns_verdict(why: str | None, required: bool) -> tuple[str, str] | None:
    """What to do with a netns test: None (run it), ("skip", reason) or ("fail", reason)."""
    if why is None:
        return None
    if required:
        return "fail", f"network-namespace test cannot run ({why}) and {REQUIRE_NETNS}=1 requires it"
    return "skip", f"network-namespace test: {why} (set {REQUIRE_NETNS}=1 to make this a failure)"


def pytest_runtest_setup(item):
    if item.get_closest_marker("netns") is None:
        return
    verdict = netns_verdict(_netns_unavailable(), os.environ.get(REQUIRE_NETNS) == "1")
    if verdict is not None:
        what, reason = verdict
        (pytest.fail if what == "fail" else pytest.skip)(reason)


@pytest.fixture(scope="session")
def example1_pki(tmp_path_factory):
    """A fleet CA "example1" and a certificate for every process of deploy/secure/hosts.toml."""
    from shared import pki
    d = tmp_path_factory.mktemp("pki")
    pki.init_ca(d, "example1")
    for n in ("coordinator", "leader", "agent/1", "agent/2", "agent/3", "observer/viewer"):
        pki.issue(d, n)
    return d
