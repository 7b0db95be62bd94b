"""``radrv report``: the numbers against counts made independently from the MCAP bytes, the plotted
series against the recorded messages, the credible bands against mpmath, and the page as a browser
draws it."""

from __future__ import annotations

import io
import itertools
import json
import shutil
import subprocess
from collections import Counter
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

import mpmath
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_rewrite import Record, rewrite
from radrv.cli import main
from radrv.cli.report import make_report
from radrv.record.credible import central_interval
from radrv.record.metadata import recorded_config
from radrv.record.report import estimates_figure, parameter_bands, requirement_series, requirements_figure
from radrv.record.session import Envelope, read_session
from radrv.record.summary import decisions as report_decisions
from radrv.runtime.instance import instance_of
from radrv.runtime.messages import SPEED_MODES

SESSIONS_DIR = Path(__file__).parent / "data" / "sessions"
SESSIONS = sorted(SESSIONS_DIR.glob("*.mcap"))


def raw_messages(path: Path) -> list[tuple[str, int, dict[str, Any]]]:
    """(key, log time, JSON object) of every radrv data message, read with the mcap library alone."""
    out = []
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            stage = channel.topic.split("/")[2]
            if stage in ("sensor", "observer", "estimator", "verifier", "adapter"):
                out.append((channel.topic, message.log_time, json.loads(message.data)))
    return out


def independent_counts(path: Path) -> dict[str, Any]:
    """The summary's numbers, from state names and raw JSON (not the model's roles, not radrv's decoder)."""
    msgs = raw_messages(path)
    moves = [m for k, _, m in msgs if k.endswith("/observer/transition") and m["src"] != m["dst"]]
    into = Counter(m["dst_name"] for m in moves)
    commands = [m for k, _, m in msgs if k.endswith("/adapter/command")]
    controller = [m for k, _, m in msgs if k.endswith("/sensor/controller")]
    episodes = [m["episode"] for k, _, m in msgs if k.endswith(("/sensor/controller", "/sensor/trajectory"))]
    stamps = [m["stamp_ns"] for _, _, m in msgs]
    compliant = sum(b["stamp_ns"] - a["stamp_ns"] for a, b in itertools.pairwise(controller)
                    if a["mode"] == "compliant")
    if controller and controller[-1]["mode"] == "compliant":
        compliant += max(stamps) - controller[-1]["stamp_ns"]
    autonomous_loops = sum(1 for k, _, m in msgs if k.endswith("/observer/transition")
                           and m["src_name"] == m["dst_name"] == "autonomousResolution")
    estimates = [m for k, _, m in msgs if k.endswith("/estimator/estimate")]
    latest = {m["estimate_seq"]: m for k, _, m in msgs if k.endswith("/verifier/verdict")}  # the complete set
    violations: dict[str, Counter[str]] = {"nominal": Counter(), "compliant": Counter()}
    for vs in latest.values():
        for v in vs["verdicts"]:
            violations[v["mode"]][v["name"]] += v["satisfied"] is False
    return {
        "attempts": max(episodes) + 1,
        "completions": into["dressingComplete"],
        "aborts": into["abortTask"],
        "escalations": into["undetectedEscalation"],
        "hri": (into["requestHRI"], sum(1 for m in moves if (m["src_name"], m["dst_name"]) ==
                                        ("requestHRI", "snagMitigated"))),
        "autonomous": (into["autonomousResolution"], into["autonomousResolution"] + autonomous_loops,
                       sum(1 for m in moves if (m["src_name"], m["dst_name"]) ==
                           ("autonomousResolution", "snagMitigated"))),
        "commands": len(commands),
        "estimates": sum(1 for k, _, _ in msgs if k.endswith("/estimator/estimate")),
        "verdict_sets": len({m["estimate_seq"] for k, _, m in msgs if k.endswith("/verifier/verdict")}),
        "trajectories_completed": sum(1 for k, _, m in msgs
                                      if k.endswith("/sensor/trajectory") and m["complete"]),
        "time_compliant_s": compliant / 1e9,
        "final_estimate": {b["mode"]: b["params"] for b in estimates[-1]["modes"]} if estimates else {},
        "violations": {mode: {n: c for n, c in counts.items() if c} for mode, counts in violations.items()},
    }


@pytest.fixture(scope="module")
def reports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict[str, Any]]]:
    out = tmp_path_factory.mktemp("reports")
    return {p.stem: make_report(p, out / f"{p.stem}.html") for p in SESSIONS}


@pytest.mark.parametrize("path", SESSIONS, ids=[p.stem for p in SESSIONS])
def test_the_summary_counts_what_the_recording_holds(path: Path, reports: dict[str, Any]) -> None:
    _, summary = reports[path.stem]
    want = independent_counts(path)
    (robot,) = summary["robots"]
    m = robot["mitigations"]
    got = {k: robot[k] for k in ("attempts", "completions", "aborts", "escalations", "commands", "estimates",
                                 "verdict_sets", "trajectories_completed", "final_estimate", "violations")}
    got["hri"] = (m["hri"]["chosen"], m["hri"]["succeeded"])
    got["autonomous"] = (m["autonomous"]["chosen"], m["autonomous"]["attempts"], m["autonomous"]["succeeded"])
    got["time_compliant_s"] = pytest.approx(robot["time_compliant_s"], abs=1e-9)
    assert got == want
    assert summary["model"]["hash"] and summary["config"]["sha256"]


def test_the_sessions_show_the_outcomes_they_were_made_for(reports: dict[str, Any]) -> None:
    robot = {name: s["robots"][0] for name, (_, s) in reports.items()}
    # the session was made for escalations that end in aborts (each one does)
    assert robot["escalation_abort"]["aborts"] == robot["escalation_abort"]["escalations"] >= 1
    hri = robot["snag_hri"]["mitigations"]["hri"]  # a snag the user freed when asked
    assert hri["succeeded"] >= 1 and hri["success_rate"] == hri["succeeded"] / hri["chosen"]
    assert robot["autonomous_recovery"]["mitigations"]["autonomous"]["succeeded"] >= 1
    assert robot["nominal"]["aborts"] == 0 and robot["nominal"]["completions"] >= 1


@pytest.mark.parametrize("name", ["snag_hri", "drift"])
def test_the_plots_have_every_recorded_point(name: str) -> None:
    path = SESSIONS_DIR / f"{name}.mcap"
    session = read_session(path)
    data = session.robots["r1"]
    instance = instance_of(recorded_config(session.metadata, name))
    want = independent_counts(path)
    bands = parameter_bands(data)
    # every parameter at every speed mode, fastest first, one point per estimate
    assert all(list(per_mode) == list(SPEED_MODES) for per_mode in bands.values())
    assert {len(t) for per_mode in bands.values() for t, *_ in per_mode.values()} == {want["estimates"]}
    # the values are the recorded ones, read without radrv's decoder
    recorded = [m for k, _, m in raw_messages(path) if k.endswith("/estimator/estimate")]
    for i, mode in enumerate(SPEED_MODES):
        assert [m["modes"][i]["mode"] for m in recorded] == [mode] * len(recorded)
        for p, per_mode in bands.items():
            assert list(per_mode[mode][1]) == [m["modes"][i]["params"][p] for m in recorded], (p, mode)
    series = requirement_series(data)
    assert list(series) == list(SPEED_MODES)
    assert {len(s["t"]) for per in series.values() for s in per.values()} == {want["verdict_sets"]}
    assert all(set(per) >= {"H1", "H2", "H3", "H4", "H5"} for per in series.values())
    # the drawn lines: each step line has one point per message plus the session's end
    fig = estimates_figure(data, instance, session.start_ns, None)
    drawn = [len(line.get_xdata()) for ax in fig.axes for line in ax.lines]
    assert drawn and set(drawn) == {want["estimates"] + 1}
    # a line per mode where the modes learn apart (the dressing states'), one where they learn alike
    per_mode = {b.param for s in instance.dressing for b in instance.branches[s] if b.param}
    lines = {ax.get_title(loc="left").split()[0]: sorted(str(line.get_label()) for line in ax.lines)
             for ax in fig.axes if ax.get_visible()}
    assert lines == {p: ["estimate (compliant)", "estimate (nominal)"] if p in per_mode
                     else ["estimate (every speed)"] for p in bands}
    fig = requirements_figure(data, session.start_ns)
    drawn = [len(line.get_xdata()) for ax in fig.axes for line in ax.lines if line.get_label() == "value"]
    assert len(drawn) == sum(len(per) for per in series.values()) and set(drawn) == {want["verdict_sets"] + 1}
    # one column per mode, each panel titled by its property and mode
    titles = [ax.get_title(loc="left") for ax in fig.axes if ax.get_title(loc="left")]
    assert sorted(t.split(":")[0] for t in titles) == sorted(f"{name} at {mode} speed" for mode, per in
                                                            series.items() for name in per)


def test_each_band_holds_its_estimate() -> None:
    data = read_session(SESSIONS_DIR / "snag_hri.mcap").robots["r1"]
    for p, per_mode in parameter_bands(data).items():
        for mode, (_t, value, lower, upper) in per_mode.items():
            assert np.all(lower < upper), (p, mode)
            # the estimate is the posterior mean, which a 95% band of a Beta this wide contains
            assert np.all((lower <= value) & (value <= upper)), (p, mode)


@pytest.mark.parametrize(("a", "b"), [(0.5, 0.5), (1.0, 9.0), (8.5, 1.5), (200.0, 30.0), (0.7, 2000.0)])
def test_credible_intervals_agree_with_mpmath(a: float, b: float) -> None:
    lower, upper = central_interval(np.array([a]), np.array([b]), 0.95)
    assert float(mpmath.betainc(a, b, 0, lower[0], regularized=True)) == pytest.approx(0.025, abs=1e-9)
    assert float(mpmath.betainc(a, b, 0, upper[0], regularized=True)) == pytest.approx(0.975, abs=1e-9)


def test_the_force_envelope_stays_bounded_and_keeps_the_extremes() -> None:
    rng = np.random.default_rng(7)
    values = rng.normal(10, 2, 100_000)
    env = Envelope(max_bins=500)
    for i, v in enumerate(values):
        env.add(i * 1_000_000, float(v))  # 100 s at 1 kHz
    starts, low, high = env.series()
    assert len(starts) <= 500 and env.samples == len(values)
    assert min(low) == values.min() and max(high) == values.max()
    assert starts == sorted(starts)


def test_the_hidden_truth_follows_the_drift(reports: dict[str, Any]) -> None:
    from radrv.services.controller.scenario import load_scenario, model_params

    _, summary = reports["drift"]
    scenario = load_scenario(summary["simulation"]["scenario"])
    robot = summary["robots"][0]
    final = scenario.truth_at(robot["attempts"] - 1)
    assert final != scenario.truth_at(0)
    assert robot["truth"] == model_params(final, 1.0, scenario.speed_exponent)


def test_the_page_is_self_contained_and_holds_the_summary(reports: dict[str, Any]) -> None:
    page, summary = reports["snag_hri"]
    text = page.read_text()
    assert text.count("<img ") == 3 and text.count("src='data:image/png;base64,") == 3
    assert "http://" not in text and "https://" not in text  # opens without a network
    embedded = text.split("<pre>", 1)[1].split("</pre>", 1)[0]
    import html

    assert json.loads(html.unescape(embedded)) == summary
    # every decision is on the page with its reason (the adapter's words, as recorded)
    data = read_session(SESSIONS_DIR / "snag_hri.mcap").robots["r1"]
    chosen = [data.commands[i] for i, _ in report_decisions(data)]
    assert {c.action for c in chosen} >= {"compliant", "hri"}
    for command in chosen:
        assert html.escape(command.reason) in text, command.reason
    decisions = summary["robots"][0]["decisions"]
    assert sum(decisions.values()) == len(chosen)
    # the last estimates per speed mode beside the truth at each mode's speed
    robot = summary["robots"][0]
    assert set(robot["final_estimate"]) == {"nominal", "compliant"}
    for mode in ("nominal", "compliant"):
        assert f"<th>{mode} estimate</th><th>truth at {mode} speed</th>" in text
    assert f"<td class='n'>{robot['final_estimate']['compliant']['P2']:.3f}</td>" in text


def test_a_payload_the_services_refuse_is_listed_not_fatal(tmp_path: Path) -> None:
    """A recording holds what was on the wire, bad payloads too: the report lists them."""
    src = SESSIONS_DIR / "snag_hri.mcap"
    bad = tmp_path / "bad.mcap"

    def inject(records: list[Record]) -> list[Record]:
        out, injected = [], 0
        for r in records:
            out.append(r)
            if r.topic.endswith("/estimator/estimate") and injected < 2:
                payload = (b"{not json" if injected == 0
                           else r.data.replace(b'"robot":"r1"', b'"robot":"r2"'))
                out.append(r._replace(data=payload))
                injected += 1
        return out

    rewrite(src, bad, inject)
    page, summary = make_report(bad, tmp_path / "bad.html")
    assert summary["rejected"] == {"rad/r1/estimator/estimate": 2}
    assert summary["robots"][0]["estimates"] == independent_counts(src)["estimates"]
    text = page.read_text()
    assert "2 recorded payloads this radrv refuses" in text and "robot &#x27;r2&#x27;" in text


def test_cli_writes_beside_the_recording_and_prints_json(tmp_path: Path) -> None:
    copy = tmp_path / "session.mcap"
    shutil.copy(SESSIONS_DIR / "escalation_abort.mcap", copy)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["report", str(copy), "--json"]) == 0
    summary = json.loads(buf.getvalue())
    assert (tmp_path / "session.html").is_file()
    counted = independent_counts(copy)
    assert summary["robots"][0]["aborts"] == counted["aborts"] >= 1
    assert summary["robots"][0]["commands"] == counted["commands"]


def test_a_damaged_file_is_one_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((SESSIONS_DIR / "nominal.mcap").read_bytes()[:5000])
    assert main(["report", str(cut), "-o", str(tmp_path / "cut.html")]) == 2
    err = capsys.readouterr().err
    assert "radrv recover" in err and "Traceback" not in err
    assert not (tmp_path / "cut.html").exists()


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium (apt install chromium)")
def test_a_browser_draws_the_page(reports: dict[str, Any], tmp_path: Path) -> None:
    from PIL import Image

    page, _ = reports["autonomous_recovery"]
    shot = tmp_path / "shot.png"
    subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    f"--screenshot={shot}", "--window-size=1280,2400", page.as_uri()],
                   check=True, capture_output=True, timeout=120)
    image = np.asarray(Image.open(shot).convert("RGB"))
    assert image.shape == (2400, 1280, 3)
    # not blank: plots and text in many colours, and the estimates' blue bands among them
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 200
    assert image.std() > 20
    blue = 0.6 * np.array([0x90, 0xCA, 0xF9]) + 0.4 * 255  # the band's colour at its alpha, on white
    band = (np.abs(image.astype(float) - blue).sum(axis=2) < 12).sum()
    assert band > 1000, "the credible bands are not on the page"


def test_the_truth_lines_follow_the_episodes() -> None:
    """Each parameter the world has a truth for gets a dashed line holding, per episode, the
    scenario's value in that episode (the drift session's changes from its fifth attempt)."""
    from radrv.cli.report import _truth

    session = read_session(SESSIONS_DIR / "drift.mcap")
    cfg = recorded_config(session.metadata, "drift")
    truth = _truth(session.metadata["simulation"]["scenario"], cfg)
    data = session.robots["r1"]
    fig = estimates_figure(data, instance_of(cfg), session.start_ns, truth)
    episodes = sorted({s.episode for s in data.states})
    drawn: dict[str, dict[str, list[float]]] = {"nominal": {}, "compliant": {}}
    for ax in fig.axes:
        for line in ax.lines:
            for mode in SPEED_MODES:
                if line.get_label() == f"truth ({mode} speed)":
                    drawn[mode][ax.get_title(loc="left").split()[0]] = list(line.get_ydata())
    assert truth is not None and set(drawn["nominal"]) == set(truth(0)[0])
    for i, mode in enumerate(SPEED_MODES):
        for p, ys in drawn[mode].items():
            assert ys[:-1] == [truth(e)[i][p] for e in episodes], (p, mode)
    assert any(len(set(ys)) > 1 for ys in drawn["nominal"].values())  # the drift shows
    # the compliant speed's truth is drawn where it differs from the nominal speed's (the snag risks)
    assert drawn["compliant"]
    assert set(drawn["compliant"]) == {p for p in truth(0)[0] if any(truth(e)[1][p] != truth(e)[0][p]
                                                                    for e in episodes)}
