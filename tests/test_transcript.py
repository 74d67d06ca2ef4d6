"""A run's calls to the in-process core, kept and given again (bench.unit.transcript): the file keeps every
call and answer, the core that made it answers alike, and a different answer is found at its call."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from bench.apps import campaign, mutate
from bench.paths import ROOT
from bench.unit import transcript
from bench.unit.direct import in_process

SCENARIO = ROOT / "scenarios" / "section4.toml"
# a plain case (its samples in blocks) and a restart fault (frame by frame, two cores: a NEW call mid-transcript)
CASES = (
    f'[[case]]\nid = "plain"\nscenario = "{SCENARIO}"\nset = {{ mission = {{ duration_s = 20.0 }} }}\n'
    f'[[case]]\nid = "restart"\nscenario = "{SCENARIO}"\n'
    "faults = ['restart@20']\nset = { mission = { duration_s = 40.0 } }\nexpect = 'fail'\n"
    "expect_failures = ['aborted: the unit restarted', 'max_heading_error_deg', 'max_tilt_error_deg']\n"
)


def _recorded(tmp_path: Path, case: int) -> tuple[transcript.Transcript, str]:
    p = tmp_path / "c.toml"
    p.write_text(CASES, encoding="utf-8")
    camp = campaign.load(p)
    tr = transcript.Transcript()
    h: Any = hashlib.blake2b(digest_size=16)

    from contextlib import contextmanager

    @contextmanager
    def loop():  # type: ignore[no-untyped-def]
        with in_process(h, tr) as lp:
            yield lp

    r = campaign.run_case(camp, camp.cases[case], None, loop=loop)
    assert r.outcome == "passed", r.message
    return tr, h.hexdigest()


def test_a_transcript_keeps_every_call_and_the_core_answers_it_alike(tmp_path: Path) -> None:
    plain, _ = _recorded(tmp_path, 0)
    assert set(plain.kind) == {transcript.NEW, transcript.FRAME, transcript.POLL, transcript.FRAMES}
    assert sum(b[0].shape[0] for b in plain.blocks) >= 2000  # every sample, in blocks
    tr, emitted = _recorded(tmp_path, 1)
    assert tr.kind.count(transcript.NEW) == 2  # the start and the restart
    tr.emitted = emitted
    path = tmp_path / "t.npz"
    tr.save(path)
    back = transcript.load(path)
    assert (back.kind, back.t_us, back.key, back.data, back.digest) == (tr.kind, tr.t_us, tr.key, tr.data, tr.digest)
    assert back.emitted == emitted
    assert all(
        (a == x).all() and (b == y).all() and (c == z).all()
        for (a, b, c), (x, y, z) in zip(back.blocks, tr.blocks, strict=True)
    )
    assert transcript.replay(back) is None
    assert transcript.replay_all(tmp_path) == []


def test_an_answer_otherwise_is_found_at_its_call(tmp_path: Path) -> None:
    plain, _ = _recorded(tmp_path, 0)
    tr, _ = _recorded(tmp_path, 1)
    for kind, one in ((transcript.FRAME, tr), (transcript.FRAMES, plain), (transcript.POLL, tr)):
        i = len(one.kind) - 1 - one.kind[::-1].index(kind)  # the last call of this kind
        bad = transcript.Transcript(one.kind, one.t_us, one.key, one.data, list(one.digest), one.blocks)
        bad.digest[i] = bytes(transcript.DIGEST_BYTES)
        assert transcript.replay(bad) == i
        assert transcript.replay(bad, to_the_end=True) == i
    bad.save(tmp_path / "bad.npz")
    assert transcript.replay_all(tmp_path) == ["bad"]
    # the case, given a transcript the core answers otherwise, is run in full (and passes: the core is right)
    folder = tmp_path / "tr"
    folder.mkdir()
    bad.emitted = "not the core's"
    bad.save(transcript.path_for(folder, "restart"))
    plain.emitted = "the core's"
    plain.save(transcript.path_for(folder, "plain"))
    camp = campaign.load(tmp_path / "c.toml")
    res = mutate.first_not_passed(camp, transcripts=folder)
    assert res["case"] is None and res["digests"] == {"plain": "the core's", "restart": res["digests"]["restart"]}
    assert res["digests"]["restart"] != "not the core's"  # run, and hashed as it ran
