"""``bench schema KIND [--out FILE]``: the JSON Schema of an input file (KIND: scenario, campaign, equivalent,
requirements, bus-config, manifest), as editors use it: a TOML file declares it with taplo's ``#:schema PATH``
directive on its first line; the shipped ones point at ``schemas/``, which ``make schemas`` writes."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pydantic import BaseModel

from bench.cli import checks
from bench.model import files, inputs
from bench.model.scenario_file import ScenarioFile

MODELS: dict[str, tuple[type[BaseModel], str]] = {
    "scenario": (ScenarioFile, "A scenario of the heading bench (scenarios/*.toml)"),
    "campaign": (inputs.CampaignFile, "A campaign of the heading bench (campaigns/*.toml)"),
    "equivalent": (inputs.EquivalentFile, "The mutants argued equivalent (campaigns/*.equivalent.toml)"),
    "requirements": (inputs.RequirementsFile, "The requirement catalogue (campaigns/requirements.toml)"),
    "bus-config": (inputs.BusSection, "The [default] section of a python-can configuration file (--bus-config)"),
    "manifest": (inputs.Manifest, "A run's manifest (STEM.manifest.json, read by bench replay)"),
}


def text(kind: str) -> str:
    """The schema of ``kind`` as the file ``schemas/KIND.schema.json`` holds it."""
    model, title = MODELS[kind]
    return json.dumps(files.schema(model, title), indent=2, sort_keys=True) + "\n"


def schema(args: argparse.Namespace) -> int:
    out = text(args.kind)
    if args.out:
        Path(args.out).write_text(out, encoding="utf-8")
        print(f"schema:   {args.out}")
    else:
        sys.stdout.write(out)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser("schema", help="the JSON Schema of an input file (for editors and validators)")
    s.add_argument("kind", choices=sorted(MODELS))
    s.add_argument("--out", type=checks.writable_file, default=None, help="write it here (default: stdout)")
    s.set_defaults(func=schema)
