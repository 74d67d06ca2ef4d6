"""``bench review FILE.rrd [--web]``: a recording in the Rerun viewer (native, or web on 127.0.0.1).

The viewer is started on free ports of its own, bound to 127.0.0.1, so the recording goes to no other
viewer that may be listening on Rerun's default port, and nobody else's goes to it. A file that is
not a readable recording is refused before any viewer starts.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
from pathlib import Path

from bench.errors import BenchError


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def check_recording(path: Path) -> int:
    """How many chunks ``path`` holds; BenchError if it is missing, empty or not a Rerun recording."""
    from rerun.chunk import RrdReader

    if not path.is_file():
        raise BenchError(f"{path}: no such recording")
    try:
        chunks = sum(1 for _ in RrdReader(str(path)).stream())
    except Exception as exc:  # rerun's reader raises its own (non-BenchError) types on a damaged file
        raise BenchError(f"{path}: not a Rerun recording ({exc})") from None
    if chunks == 0:
        raise BenchError(f"{path}: an empty recording")
    return chunks


def command(path: Path, web: bool, grpc_port: int, web_port: int) -> list[str]:
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    cmd = [exe, "--bind", "127.0.0.1", "--port", str(grpc_port)]
    if web:
        cmd += ["--serve-web", "--web-viewer-port", str(web_port)]
    return [*cmd, str(path)]


def web_url(grpc_port: int, web_port: int) -> str:
    """The page of the web viewer, pointed at the recording's own gRPC server."""
    return f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp://127.0.0.1:{grpc_port}/proxy"


def review(args: argparse.Namespace) -> int:
    path = Path(args.file)
    check_recording(path)
    grpc_port, web_port = free_port(), free_port()
    cmd = command(path, args.web, grpc_port, web_port)
    print(" ".join(cmd), file=sys.stderr)
    if args.web:
        print(f"web viewer: {web_url(grpc_port, web_port)}", file=sys.stderr, flush=True)
    return subprocess.call(cmd)


def add_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    v = sub.add_parser("review", help="open a recording in the Rerun viewer")
    v.add_argument("file")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead")
    v.set_defaults(func=review)
