"""Where the project's files are, said once: the checkout the package runs from."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DBC_PATH = ROOT / "dbc" / "heading.dbc"
SCENARIOS = ROOT / "scenarios"
BUILD = ROOT / "build"
RUNS = ROOT / "runs"
DEFAULT_SCENARIO = SCENARIOS / "section4.toml"
