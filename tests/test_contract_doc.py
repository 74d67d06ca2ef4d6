"""docs/CONTRACT.md's frame tables are the DBC's (python -m bench.contract.doc rewrites them)."""

from __future__ import annotations

from bench.contract import doc
from conftest import ROOT


def test_the_contracts_frame_tables_are_made_from_the_dbc() -> None:
    text = (ROOT / "docs" / "CONTRACT.md").read_text()
    assert doc.rewrite(text) == text, "docs/CONTRACT.md is stale: run python -m bench.contract.doc"
    for name in ("INTEG_COUNTS", "ATTITUDE", "HC_COMMAND", "LOCKSTEP", "UPDATE_DIVIDER"):
        assert name in text
