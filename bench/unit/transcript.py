"""What the in-process core was given and what it answered, call by call (a run's transcript), and that
transcript given again to another build of the core (``bench mutate``'s mutants, its coverage build).

Why a replay stands for a run: in-process (:class:`~bench.unit.direct.DirectBus`, on the simulated
clock) the bench is a function of the core's answers alone: given the same answers it makes the same
calls at the same times. So a core that answers every call of a transcript as the recorded core did
would have been given those very calls in a run of the case, and answered them the same: its frames, and
so the case's verdict, are the recorded run's. Where an answer differs, :func:`replay` says at which call,
and the case must be run in full to be judged.

Calls, as :class:`~bench.unit.core.Core` makes them: ``NEW`` (a core started at ``t_us``: hc_init, also
a restart), ``FRAME`` (hc_handle_frame), ``POLL`` (hc_poll), ``FRAMES`` (hc_handle_frames: a block of
frames, each at its own time). Times in us of the unit's clock. The inputs are kept as given; each answer
as a 16-byte BLAKE2b digest of its frames (ids, lengths, bytes, and for a block the frame each reply
came after and how many frames the core took).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from bench.unit.core import Core

NEW, FRAME, POLL, FRAMES = 0, 1, 2, 3
DIGEST_BYTES = 16


def digest_frames(frames: list[tuple[int, bytes]]) -> bytes:
    """The digest of hc_handle_frame's or hc_poll's answer."""
    h = hashlib.blake2b(digest_size=DIGEST_BYTES)
    for frame_id, data in frames:
        h.update(struct.pack("<IB", frame_id, len(data)) + data)
    return h.digest()


def digest_block(tx: npt.NDArray[np.void], src: npt.NDArray[np.uint32], done: int) -> bytes:
    """The digest of hc_handle_frames' answer (the records' fields, not their padding)."""
    h = hashlib.blake2b(digest_size=DIGEST_BYTES)
    for name in ("id", "len", "data"):
        h.update(np.ascontiguousarray(tx[name]).tobytes())
    h.update(np.ascontiguousarray(src, dtype=np.uint32).tobytes())
    h.update(struct.pack("<Q", done))
    return h.digest()


@dataclass
class Transcript:
    """The calls of one run in order; ``emitted``: the run's hash of the frames its unit emitted
    (:attr:`bench.unit.direct.DirectBus.emitted`), what a replay that matches stands for."""

    kind: list[int] = field(default_factory=list)
    t_us: list[int] = field(default_factory=list)
    key: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)  # FRAME's bytes (b"" for the others)
    digest: list[bytes] = field(default_factory=list)
    blocks: list[tuple[npt.NDArray[np.int64], npt.NDArray[np.uint32], npt.NDArray[np.uint8]]] = field(
        default_factory=list
    )  # FRAMES' inputs, in order
    emitted: str = ""

    def _add(self, kind: int, t_us: int, key: int = 0, data: bytes = b"", digest: bytes = b"") -> None:
        self.kind.append(kind)
        self.t_us.append(t_us)
        self.key.append(key)
        self.data.append(data)
        self.digest.append(digest.ljust(DIGEST_BYTES, b"\0"))

    # -- what DirectBus tells, after each call
    def new(self, t_us: int) -> None:
        self._add(NEW, t_us)

    def frame(self, t_us: int, key: int, data: bytes, out: list[tuple[int, bytes]]) -> None:
        self._add(FRAME, t_us, key, data, digest_frames(out))

    def poll(self, t_us: int, out: list[tuple[int, bytes]]) -> None:
        self._add(POLL, t_us, digest=digest_frames(out))

    def frames(
        self,
        t_us: npt.NDArray[np.int64],
        ids: npt.NDArray[np.uint32],
        data: npt.NDArray[np.uint8],
        out: tuple[npt.NDArray[np.void], npt.NDArray[np.uint32], int],
    ) -> None:
        self.blocks.append((np.array(t_us, dtype=np.int64), np.array(ids, dtype=np.uint32), np.array(data, np.uint8)))
        self._add(FRAMES, 0, len(self.blocks) - 1, digest=digest_block(*out))

    # -- a file
    def save(self, path: Path) -> None:
        blob = b"".join(self.data)
        e = (np.zeros(0, np.int64), np.zeros(0, np.uint32), np.zeros((0, 8), np.uint8))
        bt, bid, bdata = (np.concatenate([b[i] for b in self.blocks]) if self.blocks else e[i] for i in range(3))
        np.savez(
            path,
            kind=np.array(self.kind, dtype=np.uint8),
            t_us=np.array(self.t_us, dtype=np.int64),
            key=np.array(self.key, dtype=np.uint64),
            data_len=np.array([len(d) for d in self.data], dtype=np.int64),
            blob=np.frombuffer(blob, dtype=np.uint8),
            digest=np.frombuffer(b"".join(self.digest), dtype=np.uint8).reshape(-1, DIGEST_BYTES),
            block_len=np.array([b[0].shape[0] for b in self.blocks], dtype=np.int64),
            block_t_us=bt,
            block_ids=bid,
            block_data=bdata.reshape(-1, 8),
            emitted=np.array(self.emitted),
        )


def load(path: Path) -> Transcript:
    """A transcript :meth:`Transcript.save` wrote."""
    with np.load(path, allow_pickle=False) as z:
        tr = Transcript(
            kind=z["kind"].tolist(),
            t_us=z["t_us"].tolist(),
            key=z["key"].tolist(),
            digest=[bytes(d) for d in z["digest"]],
            emitted=str(z["emitted"]),
        )
        blob, ends = z["blob"].tobytes(), np.cumsum(z["data_len"]).tolist()
        tr.data = [blob[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]
        cut = np.cumsum(z["block_len"])[:-1]
        tr.blocks = (
            list(
                zip(
                    np.split(z["block_t_us"], cut),
                    np.split(z["block_ids"], cut),
                    np.split(z["block_data"], cut),
                    strict=True,
                )
            )
            if z["block_len"].size
            else []
        )
    return tr


def replay(tr: Transcript, *, to_the_end: bool = False) -> int | None:
    """Give the core now loaded (:func:`bench.unit.core.use`) the transcript's calls in order: the index
    of the first call it answers otherwise than the transcript says, or None where it answers every one
    alike. ``to_the_end``: every call made whatever the answers (a sanitizer's or coverage's build run
    over all of the transcript's inputs); the first difference is still returned."""
    first: int | None = None
    core: Core | None = None
    for i, kind in enumerate(tr.kind):
        if kind == NEW:
            core = Core(tr.t_us[i])
            continue
        if core is None:
            raise ValueError("a transcript whose first call is not a core's start")
        if kind == FRAME:
            got = digest_frames(core.handle_frame(tr.t_us[i], tr.key[i], tr.data[i]))
        elif kind == POLL:
            got = digest_frames(core.poll(tr.t_us[i]))
        else:
            got = digest_block(*core.handle_frames(*tr.blocks[tr.key[i]]))
        if got != tr.digest[i] and first is None:
            first = i
            if not to_the_end:
                return first
    return first


def path_for(folder: Path, case_id: str) -> Path:
    """Where a campaign case's transcript is kept in ``folder``."""
    return folder / (case_id.replace("/", "_") + ".npz")


def replay_all(folder: Path) -> list[str]:
    """Every transcript in ``folder`` given in full to the core now loaded (a sanitizer's or coverage's
    build): the names of those it answered otherwise than recorded."""
    return [p.stem for p in sorted(folder.glob("*.npz")) if replay(load(p), to_the_end=True) is not None]
