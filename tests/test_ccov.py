"""The C core's line coverage over the campaign (gcov): every line the campaign never executes is explained."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.apps import campaign, ccov
from bench.paths import ROOT


def test_a_line_is_in_the_function_above_it() -> None:
    src = ["static int f(int x)", "{", "    return x;", "}", "", "void g(void)", "{", "    h();", "}"]
    assert ccov.function_of(src, 3) == "f" and ccov.function_of(src, 8) == "g"


@pytest.mark.slow
def test_every_line_the_quick_campaign_never_executes_is_explained(tmp_path: Path) -> None:
    cov = ccov.measure(campaign.load(ROOT / "campaigns" / "acceptance.toml", quick=True), tmp_path / "gcov")
    missing, stale = ccov.unexplained(cov)
    assert missing == [] and stale == []
    total = sum(len(fc.lines) for fc in cov.values())
    done = sum(len(fc.executed) for fc in cov.values())
    assert done / total > 0.9 and "firmware_stub/src/hc_core.c" in cov  # the core's files, counted
    assert "**not explained**" not in ccov.text(cov)
