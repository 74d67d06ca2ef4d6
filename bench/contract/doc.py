"""The frame tables of docs/CONTRACT.md, made from the DBC (``python -m bench.contract.doc FILE`` rewrites
them in place, between the ``<!-- dbc:begin -->`` and ``<!-- dbc:end -->`` lines; a test keeps them
current). Units and scaling as the DBC gives them; bits are little-endian (Intel) start|length."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from bench.contract import dbc

BEGIN, END = "<!-- dbc:begin (made by python -m bench.contract.doc; do not edit) -->", "<!-- dbc:end -->"


def _cycle(msg: Any) -> str:
    t = msg.cycle_time
    return f"{t} ms" if t else "event"


def _range(sig: Any) -> str:
    if sig.choices:
        return ", ".join(f"{int(k)} {v}" for k, v in sorted(sig.choices.items()))
    lo, hi = sig.minimum, sig.maximum
    return f"{lo:g} .. {hi:g}" if lo is not None and hi is not None else ""


def tables(db: Any | None = None) -> str:
    """One section per frame: who sends it, its id and length, its comment, and each signal."""
    db = db if db is not None else dbc.load()
    out: list[str] = []
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        senders = ", ".join(msg.senders) or "-"
        out += [
            f"#### {msg.name} (0x{msg.frame_id:03X}, {msg.length} bytes, from {senders}, {_cycle(msg)})",
            "",
            (msg.comment or "").strip(),
            "",
            "| signal | bits | scale, offset | unit | range or values | meaning |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for sig in sorted(msg.signals, key=lambda s: s.start):
            ids = ", ".join(map(str, sig.multiplexer_ids or ()))
            mux = f" (when {sig.multiplexer_signal} = {ids})" if sig.multiplexer_ids else ""
            signed = "s" if sig.is_signed else "u"
            comment = (sig.comment or "").replace("|", "/").strip()
            bits = f"{sig.start}\\|{sig.length} {signed}"
            scale = f"{sig.scale:g}, {sig.offset:g}"
            out.append(f"| {sig.name} | {bits} | {scale} | {sig.unit or ''} | {_range(sig)} | {comment}{mux} |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def rewrite(text: str, db: Any | None = None) -> str:
    """``text`` with its generated part made anew from the DBC."""
    head, sep, rest = text.partition(BEGIN)
    _, sep2, tail = rest.partition(END)
    if not sep or not sep2:
        raise ValueError(f"expected the lines {BEGIN!r} and {END!r}")
    return f"{head}{BEGIN}\n\n{tables(db)}\n{END}{tail}"


def main(argv: list[str]) -> int:
    path = Path(argv[0]) if argv else Path("docs/CONTRACT.md")
    path.write_text(rewrite(path.read_text()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
