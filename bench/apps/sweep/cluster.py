"""The Dask client: on a scheduler at an address (checked at once) or on a LocalCluster of processes."""

from __future__ import annotations

import os
from typing import Any

from bench.errors import BenchError


def connect(scheduler: str | None, workers: int | None, dashboard: str | None) -> Any:
    """A Dask client: on the scheduler at that address, or on a new LocalCluster of processes (one thread
    each: the work is the C core's) with its dashboard at ``dashboard`` (None or "none": without one).
    BenchError if the scheduler does not answer."""
    import logging

    from dask.distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler:
        reachable(scheduler)
        try:
            return Client(scheduler, timeout="10s")  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError, ValueError) as e:
            raise BenchError(f"--scheduler {scheduler}: no Dask scheduler answers there ({e})") from None
    cluster = LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None if dashboard in (None, "none") else dashboard,
        silence_logs=logging.ERROR,
    )
    return Client(cluster)  # type: ignore[no-untyped-call]


def reachable(address: str, timeout_s: float = 5.0) -> None:
    """BenchError unless something listens at a scheduler's ``tcp://HOST:PORT`` (at once, where a Dask
    client would retry until its timeout)."""
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        port = u.port
    except ValueError:
        port = None
    if u.scheme not in ("tcp", "tls") or not u.hostname or port is None:
        raise BenchError(f"--scheduler {address}: expected tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786)")
    try:
        socket.create_connection((u.hostname, port), timeout=timeout_s).close()
    except OSError as e:
        raise BenchError(f"--scheduler {address}: no Dask scheduler answers there ({e.strerror or e})") from None
