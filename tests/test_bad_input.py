"""Bad input, as a user gives it: every broken scenario file and every bad option is refused before anything
is computed, sent or written, with one ``error:`` line naming the file and key or the option, exit 1 or 2,
and no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench import cli
from bench.paths import SCENARIOS

GOOD = (SCENARIOS / "section4.toml").read_text()


def sub(old: str, new: str) -> str:
    """The good file with one change (the change must apply)."""
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


def add(table: str, lines: str) -> str:
    """The good file with ``lines`` added to its existing ``[table]``."""
    return sub(f"[{table}]\n", f"[{table}]\n{lines}\n")


# (id, the file's text or bytes, what the error must say)
BROKEN_SCENARIOS: list[tuple[str, str | bytes, str]] = [
    ("empty", "", "name: missing"),
    ("not-toml", "name = \n", "not valid TOML"),
    ("binary", b"\x00\x01\x02\xff\xfe", "not UTF-8"),
    ("utf16", "name = 'x'\n".encode("utf-16"), "not UTF-8"),
    ("latin1", "name = 'caf\xe9'\n".encode("latin-1"), "not UTF-8"),
    ("name-path", sub('name = "section4"', 'name = "../../x"'), "name: expected a name of letters"),
    ("name-number", sub('name = "section4"', "name = 4"), "name: expected a string"),
    ("unknown-top", "foo = 1\n" + GOOD, "foo: unknown key"),
    ("duration-unitless", sub("duration_s = 180.0", "duration = 180"), "unknown key 'duration'"),
    ("duration-negative", sub("duration_s = 180.0", "duration_s = -1"), "mission.duration_s"),
    ("duration-zero", sub("duration_s = 180.0", "duration_s = 0"), "mission.duration_s"),
    ("duration-string", sub("duration_s = 180.0", 'duration_s = "long"'), "mission.duration_s"),
    ("duration-inf", sub("duration_s = 180.0", "duration_s = inf"), "finite"),
    ("duration-nan", sub("duration_s = 180.0", "duration_s = nan"), "finite"),
    ("duration-bool", sub("duration_s = 180.0", "duration_s = true"), "mission.duration_s"),
    ("duration-huge", sub("duration_s = 180.0", "duration_s = 1e6"), "expected at most"),
    ("duration-fraction", sub("duration_s = 180.0", "duration_s = 10.005"), "whole number of samples"),
    ("period-zero", sub("sample_period_s = 0.01", "sample_period_s = 0"), "mission.sample_period_s"),
    ("period-big", sub("sample_period_s = 0.01", "sample_period_s = 5"), "mission.sample_period_s"),
    ("latitude", sub("latitude_deg = 45.0", "latitude_deg = 95.0"), "mission.latitude_deg"),
    (
        "mission-not-table",
        sub("[mission]\nduration_s = 180.0\nsample_period_s = 0.01\nlatitude_deg = 45.0\n", "mission = 3\n"),
        "mission: expected a table",
    ),
    ("heading", sub("heading_deg = 0.0", "heading_deg = 400.0"), "initial.heading_deg"),
    ("pitch", sub("pitch_deg = 0.0", "pitch_deg = -91.0"), "initial.pitch_deg"),
    ("initial-unknown", add("initial", "yaw_deg = 1.0"), "initial.yaw_deg: unknown key"),
    ("align-negative", sub("duration_s = 2.0", "duration_s = -2.0"), "align.duration_s"),
    ("bias-est", sub('bias_estimation = "none"', 'bias_estimation = "magic"'), "align.bias_estimation"),
    ("algorithm", sub('algorithm = "second_order"', 'algorithm = "fourth"'), "unit.algorithm"),
    ("arithmetic", sub('arithmetic = "double"', 'arithmetic = "decimal"'), "unit.arithmetic"),
    ("lsb-zero", sub("lsb_deg = 0.06", "lsb_deg = 0"), "unit.lsb_deg"),
    ("lsb-big", sub("lsb_deg = 0.06", "lsb_deg = 5"), "unit.lsb_deg"),
    ("divider-fraction", add("unit", "update_divider = 2.5"), "unit.update_divider: expected a whole number"),
    ("divider-big", add("unit", "update_divider = 9"), "unit.update_divider"),
    ("orthonormalize", add("unit", "orthonormalize = 1"), "unit.orthonormalize: expected true or false"),
    ("rounding", add("unit", 'rounding = "up"'), "unit.rounding"),
    ("sine-axis", sub('axis = "z"', 'axis = "w"'), "motion.sine[0].axis: expected one of"),
    ("sine-period", sub("period_s = 384.0", "period_s = 0"), "motion.sine[0].period_s"),
    ("sine-both-units", sub("amplitude_rad = 1.5", "amplitude_rad = 1.5\namplitude_deg = 3"), "not both"),
    ("sine-no-amplitude", sub("amplitude_rad = 1.5\n", ""), "motion.sine[0].amplitude_rad: missing"),
    ("sine-unknown", sub("amplitude_rad = 1.5", "amplitude_rad = 1.5\nfreq = 2"), "motion.sine[0].freq: unknown"),
    (
        "sine-not-array",
        'name = "x"\n[mission]\nduration_s = 1.0\n[motion]\nsine = 3\n',
        "motion.sine: expected an array",
    ),
    ("sine-end-past-pattern", sub("end_s = 192.0", "end_s = 700.0"), "motion.sine[0].end_s: expected at most"),
    ("clock", sub("amplitude_rad = 1.5", 'amplitude_rad = 1.5\nclock = "wall"'), "motion.sine[0].clock"),
    ("rate-beyond-unit", sub("period_s = 1.5\n", "period_s = 0.0001\n"), "deg/s the unit takes"),
    ("counts-beyond-16-bit", sub("lsb_deg = 0.06", "lsb_deg = 0.0000001"), "16-bit counter"),
    ("quantized-interval", add("motion", "quantized = { interval_s = 0.5 }"), "motion.quantized.interval_s"),
    ("gimbal-and-sine", GOOD + '\n[[motion.gimbal]]\naxis = "outer"\namplitude_deg = 1\nperiod_s = 10\n', "not both"),
    (
        "stop-twice",
        GOOD + "\n[[stop]]\nstart_s = 4.0\nduration_s = 3.0\n[[stop]]\nstart_s = 4.0\nduration_s = 1.0\n",
        "two stops at 4 s of motion",
    ),
    ("stop-after-end", GOOD + "\n[[stop]]\nstart_s = 5000.0\nduration_s = 3.0\n", "stop[0].start_s: expected a time"),
    ("stop-no-duration", GOOD + "\n[[stop]]\nstart_s = 20.0\n", "stop[0].duration_s: missing"),
    ("stop-negative", GOOD + "\n[[stop]]\nstart_s = -2.0\nduration_s = 3.0\n", "stop[0].start_s"),
    ("sensor-axis", GOOD + "\n[sensor.w]\nbias_deg_h = 1.0\n", "sensor.w: unknown key"),
    ("sensor-key", GOOD + "\n[sensor.z]\nbias = 1.0\n", "sensor.z.bias: unknown key"),
    ("sensor-string", GOOD + '\n[sensor.z]\nbias_deg_h = "1"\n', "sensor.z.bias_deg_h"),
    ("sensor-seed", GOOD + "\n[sensor]\nseed = 1.5\n", "sensor.seed: expected a whole number"),
    ("cross-axis", GOOD + "\n[sensor.x]\ncross_axis = [1, 2]\n", "sensor.x.cross_axis: expected three numbers"),
    ("vibration-axes", GOOD + '\n[sensor.vibration]\naxes = "xx"\n', "sensor.vibration.axes"),
    ("fault-kind", GOOD + '\n[[faults.event]]\nkind = "explode"\nat_s = 4.0\n', "faults.event[0].kind"),
    ("fault-late", GOOD + '\n[[faults.event]]\nkind = "drop"\nat_s = 99999.0\n', "expected samples of the motion"),
    ("fault-in-align", GOOD + '\n[[faults.event]]\nkind = "drop"\nat_s = 0.5\n', "expected samples of the motion"),
    ("fault-count", GOOD + '\n[[faults.event]]\nkind = "drop"\nat_s = 4.0\ncount = 2.7\n', "faults.event[0].count"),
    ("fault-count-zero", GOOD + '\n[[faults.event]]\nkind = "drop"\nat_s = 4.0\ncount = 0\n', "faults.event[0].count"),
    ("fault-seed", GOOD + "\n[faults]\nseed = 1.5\n", "faults.seed: expected a whole number"),
    ("drop-rate", GOOD + "\n[faults]\ndrop_rate = 2\n", "faults.drop_rate"),
    ("limit-zero", sub("max_heading_error_deg = 0.1", "max_heading_error_deg = 0"), "limits.max_heading_error_deg"),
    ("limit-unknown", add("limits", "max_fun = 1"), "limits.max_fun: unknown key"),
    ("variant-not-table", "variant = 3\n" + GOOD, "variant: expected tables"),
]


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    return code, err


def refused(code: int, err: str, *needles: str) -> None:
    assert code in (1, 2), err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1, err
    for needle in needles:
        assert needle in errors[0], (needle, errors[0])


def test_there_are_at_least_60_broken_scenarios() -> None:
    assert len(BROKEN_SCENARIOS) >= 60
    assert len({i for i, _, _ in BROKEN_SCENARIOS}) == len(BROKEN_SCENARIOS)


@pytest.mark.parametrize(
    "text,needle", [(t, n) for _, t, n in BROKEN_SCENARIOS], ids=[i for i, _, _ in BROKEN_SCENARIOS]
)
def test_broken_scenario_is_refused_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str | bytes, needle: str
) -> None:
    path = tmp_path / "bad.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    out = tmp_path / "out"
    code, err = run_cli(["run", str(path), "--in-process", "--rrd", str(out / "run.rrd")], capsys)
    refused(code, err, str(path), needle)
    assert not out.exists()  # nothing written


# (id, arguments after "bench", what the error must say)
BAD_OPTIONS: list[tuple[str, list[str], str]] = [
    ("no-such-scenario", ["run", "nowhere.toml", "--in-process"], "nowhere.toml"),
    ("no-such-variant", ["run", str(SCENARIOS / "report_3_4_1.toml:zz"), "--in-process"], "no variant 'zz'"),
    ("duration-inf", ["run", "--in-process", "--duration-s", "inf"], "--duration-s"),
    ("duration-zero", ["run", "--in-process", "--duration-s", "0"], "--duration-s"),
    ("duration-word", ["run", "--in-process", "--duration-s", "long"], "--duration-s"),
    ("duration-fraction", ["run", "--in-process", "--duration-s", "1.005"], "whole number"),
    ("drop-rate", ["run", "--in-process", "--drop-rate", "2"], "--drop-rate"),
    ("drop-rate-negative", ["run", "--in-process", "--drop-rate", "-0.1"], "--drop-rate"),
    ("fault-count-zero", ["run", "--in-process", "--fault", "drop@2.5x0"], "--fault drop@2.5x0"),
    ("fault-kind", ["run", "--in-process", "--fault", "explode@3"], "--fault explode@3"),
    ("fault-time", ["run", "--in-process", "--fault", "drop@2..5"], "--fault drop@2..5"),
    ("fault-late", ["run", "--in-process", "--duration-s", "10", "--fault", "drop@50"], "--fault"),
    ("limit-negative", ["run", "--in-process", "--limit", "max_latency_ms=-1"], "--limit max_latency_ms=-1"),
    ("limit-nan", ["run", "--in-process", "--limit", "max_latency_ms=nan"], "--limit max_latency_ms=nan"),
    ("limit-name", ["run", "--in-process", "--limit", "x=1"], "--limit x=1"),
    ("limit-word", ["run", "--in-process", "--limit", "max_latency_ms=fast"], "--limit"),
    ("reply-timeout", ["run", "--in-process", "--reply-timeout-s", "0"], "--reply-timeout-s"),
    ("silence-timeout", ["run", "--in-process", "--silence-timeout-s", "-1"], "--silence-timeout-s"),
    ("pacing", ["run", "--in-process", "--pacing", "fast"], "--pacing"),
    ("in-process-channel", ["run", "--in-process", "-c", "vcan0"], "--in-process"),
    ("in-process-unit", ["run", "--in-process", "--unit", "/bin/true"], "--in-process"),
    ("rrd-and-no-rrd", ["run", "--in-process", "--rrd", "x.rrd", "--no-rrd"], "--no-rrd"),
    ("json-dir", ["run", "--in-process", "--json", "/tmp"], "--json"),
    ("rrd-unwritable", ["run", "--in-process", "--rrd", "/etc/hostname/x.rrd"], "--rrd"),
    ("unit-missing", ["run", "--unit", "/nonexistent/hc_unit", "-c", "vcan0"], "--unit"),
    ("unit-not-executable", ["run", "--unit", str(SCENARIOS / "section4.toml"), "-c", "vcan0"], "not executable"),
    ("connect-url", ["run", "--in-process", "--connect", "not-a-url"], "--connect"),
    ("interface", ["run", "-i", "nosuchif", "-c", "x"], "nosuchif"),
    ("bus-config-missing", ["run", "--bus-config", "/nonexistent.ini"], "--bus-config"),
    ("workers-zero", ["study", "section3", "--workers", "0"], "--workers"),
    ("study-duration-zero", ["study", "section4", "--duration-s", "0"], "--duration-s"),
    (
        "sweep-confidence",
        ["study", "sweep", str(SCENARIOS / "report_3_4_4.toml"), "--confidence", "1.5"],
        "--confidence",
    ),
    ("sweep-runs", ["study", "sweep", str(SCENARIOS / "report_3_4_4.toml"), "--runs", "0"], "--runs"),
    ("sweep-no-scenario", ["study", "sweep"], "scenario"),
    ("sweep-bad-scenario", ["study", "sweep", "nowhere.toml"], "nowhere.toml"),
    (
        "sweep-algorithm",
        ["study", "sweep", str(SCENARIOS / "report_3_4_4.toml"), "--algorithm", "magic"],
        "--algorithm",
    ),
    ("section3-case", ["study", "section3", "--cases", "3.4.9(z)"], "unknown case 3.4.9(z)"),
    ("section3-scenario", ["study", "section3", "x.toml"], "x.toml"),
    (
        "sweep-scheduler-and-dashboard",
        ["study", "sweep", "x.toml", "--scheduler", "tcp://h:1", "--dashboard", ":1"],
        "--dashboard",
    ),
    ("review-missing", ["review", "/nonexistent.rrd"], "no such recording"),
    ("replay-missing", ["replay", "/nonexistent.log"], "no such trace"),
    ("perf-what", ["perf", "everything"], "argument what"),
    ("perf-repeat", ["perf", "goals", "--repeat", "0"], "argument --repeat: expected a whole number in [1, 20]"),
    ("unknown-command", ["fly"], "invalid choice"),
]


def test_there_are_at_least_30_bad_option_sets() -> None:
    assert len(BAD_OPTIONS) >= 30


@pytest.mark.parametrize("argv,needle", [(a, n) for _, a, n in BAD_OPTIONS], ids=[i for i, _, _ in BAD_OPTIONS])
def test_bad_option_is_refused_before_any_work(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    monkeypatch.chdir(tmp_path)  # relative file names land here; nothing may be written
    runs = tmp_path / "runs"
    monkeypatch.setattr("bench.cli.run.RUNS", runs)
    monkeypatch.setattr("bench.cli.study.RUNS", runs)
    code, err = run_cli(argv, capsys)
    refused(code, err, needle)
    assert not runs.exists() and not (tmp_path / "x.rrd").exists()


def test_bad_recording_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name, data in (("empty.rrd", b""), ("garbage.rrd", b"not a recording at all" * 10)):
        path = tmp_path / name
        path.write_bytes(data)
        code, err = run_cli(["review", str(path)], capsys)
        refused(code, err, str(path))


def test_bad_manifest_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    trace = tmp_path / "run.log"
    trace.write_text("(1.000000) can0 100#0000000000000000\n")
    for text, needle in (
        ("{not json", "not valid JSON"),
        ('{"variant": null}', "run.manifest.json: scenario: missing"),
    ):
        trace.with_suffix(".manifest.json").write_text(text)
        code, err = run_cli(["replay", str(trace)], capsys)
        refused(code, err, needle)


def test_bus_config_files_are_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for text, needle in (
        ("[other]\ninterface = virtual\n", "no [default] section"),
        ("[default\n", "not a python-can"),
    ):
        ini = tmp_path / "bus.ini"
        ini.write_text(text)
        code, err = run_cli(["run", "--bus-config", str(ini), "--duration-s", "1"], capsys)
        refused(code, err, str(ini), needle)


def test_bus_config_file_names_the_bus_the_unit_is_started_on(tmp_path: Path) -> None:
    import argparse

    from bench.cli import bus

    ini = tmp_path / "bus.ini"
    ini.write_text("[default]\ninterface = virtual\nchannel = from-file\nbitrate = 500000\n")
    args = argparse.Namespace(channel=None, interface=None, bitrate=None, fd=False, bus_kwargs={}, bus_config=str(ini))
    assert bus.resolve(args, "vcan0") == {"interface": "virtual", "channel": "from-file", "bitrate": 500000}
    args.channel = "from-options"  # the command line wins over the file, as in every python-can tool
    assert bus.resolve(args, "vcan0")["channel"] == "from-options"


def test_review_binds_its_own_viewer_to_localhost() -> None:
    from bench.cli import review

    cmd = review.command(Path("x.rrd"), web=True, grpc_port=45001, web_port=45002)
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1"
    assert cmd[cmd.index("--port") + 1] == "45001" and cmd[cmd.index("--web-viewer-port") + 1] == "45002"
    assert review.free_port() not in (9876, 9090)  # never Rerun's default ports, where another viewer may listen
