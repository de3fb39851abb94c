import os

import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# one thread: on a shared 2-core machine OpenMP spinning makes torch 50x slower
torch.set_num_threads(1)


def in_ci() -> bool:
    """CI sets CI=true: there every test must run, and a skip is a failure."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


@pytest.fixture
def repo_root():
    return ROOT


# --- skips: failures under CI, one line each in the summary elsewhere ------------

_skipped = []


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


def _judge(report):
    """Under CI a skip becomes a failure that says what was missing; elsewhere it is remembered."""
    if not report.skipped or hasattr(report, "wasxfail"):
        return
    reason = _skip_reason(report)
    if in_ci():
        report.outcome = "failed"
        report.longrepr = f"required under CI=true, but skipped: {reason}"
    else:
        _skipped.append((report.nodeid, reason))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    _judge(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    _judge(outcome.get_result())


def pytest_terminal_summary(terminalreporter):
    if not _skipped:
        return
    # one line per reason, with how many tests it skipped (each a failure under CI=true)
    by_reason = {}
    for nodeid, reason in _skipped:
        by_reason.setdefault(reason, []).append(nodeid)
    lines = [f"SKIPPED {len(ids)} test(s), e.g. {ids[0]}: {reason}" for reason, ids in by_reason.items()]
    terminalreporter.section("skipped (each is a failure under CI=true)")
    for line in lines:
        terminalreporter.write_line(line)
    # scripts/test.sh collects every part's skips into its final summary
    log = os.environ.get("LCX_SKIP_LOG")
    if log:
        with open(log, "a") as f:
            f.writelines(f"pytest: {line}\n" for line in lines)
