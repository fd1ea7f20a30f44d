"""The suite's own rules (tests/conftest.py): a network-namespace test that cannot run is
a skip on a developer's machine and a failure in CI (`.ci/run` sets CORNET_REQUIRE_NETNS=1),
so a green CI run means the multi-host tests ran."""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import REQUIRE_NETNS, netns_verdict

HERE = Path(__file__).resolve().parent


def test_netns_verdict_runs_skips_or_fails():
    assert netns_verdict(None, required=True) is None and netns_verdict(None, required=False) is None
    what, reason = netns_verdict("network namespaces need root", required=False)
    assert what == "skip" and "need root" in reason
    what, reason = netns_verdict("network namespaces need root", required=True)
    assert what == "fail" and "need root" in reason and REQUIRE_NETNS in reason


def _run_marked_test(tmp_path, env_value):
    """The real conftest beside a netns_util whose unavailable() gives a reason, and one
    test marked netns: what pytest reports with CORNET_REQUIRE_NETNS=env_value."""
    tmp_path.mkdir()
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "netns_util.py").write_text("def unavailable():\n    return 'no namespaces on this box'\n")
    (tmp_path / "test_x.py").write_text("import pytest\n\n@pytest.mark.netns\ndef test_x():\n    pass\n")
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    netns: x\n")
    env = {k: v for k, v in os.environ.items() if k != REQUIRE_NETNS}
    if env_value is not None:
        env[REQUIRE_NETNS] = env_value
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rfs", "-p", "no:cacheprovider", str(tmp_path)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)


def test_an_unrunnable_netns_test_skips_by_default_and_fails_when_required(tmp_path):
    r = _run_marked_test(tmp_path / "default", None)
    assert r.returncode == 0 and "1 skipped" in r.stdout and "no namespaces on this box" in r.stdout, r.stdout
    r = _run_marked_test(tmp_path / "ci", "1")
    assert r.returncode == 1 and "1 error" in r.stdout and "no namespaces on this box" in r.stdout, r.stdout


def test_ci_requires_the_netns_tests():
    ci = (HERE.parent / ".ci" / "run").read_text()
    assert f"export {REQUIRE_NETNS}=1" in ci


def _modules_using_netns_helpers():
    for path in sorted(HERE.rglob("test_*.py")):
        text = path.read_text()
        if re.search(r"^\s*(import netns_util|from netns_util import)", text, re.M):
            yield path, text


def test_every_module_using_the_namespace_helpers_carries_the_netns_marker():
    # a module-level skipif of its own would pass CI green, skipped, under CORNET_REQUIRE_NETNS=1:
    # only the marker routes a test through conftest's skip-or-fail verdict
    found = list(_modules_using_netns_helpers())
    assert len(found) >= 4, [p.name for p, _ in found]
    for path, text in found:
        m = re.search(r"^pytestmark\s*=\s*(.+)$", text, re.M)
        assert m and "pytest.mark.netns" in m.group(1), f"{path.name}: uses netns_util without pytestmark netns"
        assert "skipif" not in m.group(1) and "nu.unavailable()" not in text.replace("def unavailable", ""), \
            f"{path.name}: skips on its own instead of through the netns marker"


def test_ci_starts_from_a_fresh_environment_with_strict_markers_and_strict_xfails():
    ci = (HERE.parent / ".ci" / "run").read_text()
    assert "rm -rf .venv" in ci.split("python3 -m venv .venv")[0], "CI must not reuse an existing .venv"
    py = (HERE.parent / "pyproject.toml").read_text()
    assert "--strict-markers" in py and "xfail_strict = true" in py


def test_every_xfail_names_the_one_symptom_it_covers():
    # an xfail without raises= also turns a crash, a hang (timeout) or an incomplete
    # recording into XFAIL: each must name the exception of its documented symptom
    for path in sorted(HERE.rglob("test_*.py")):
        for m in re.finditer(r"pytest\.mark\.xfail\(([^)]*)\)", path.read_text()):
            assert "raises=" in m.group(1), f"{path.name}: xfail without raises= ({m.group(0)[:80]})"


def test_hypothesis_runs_derandomized_in_ci():
    r = subprocess.run([sys.executable, "-c", "import conftest, hypothesis; p = hypothesis.settings.default; "
                        "print(p.derandomize, p.deadline)"], cwd=HERE, capture_output=True, text=True, timeout=60,
                       env={**os.environ, "CI": "true", "HYPOTHESIS_PROFILE": ""})
    assert r.returncode == 0 and r.stdout.split() == ["True", "None"], r.stdout + r.stderr
