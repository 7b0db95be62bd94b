"""``radrv report``'s page: one self-contained HTML file per session, pictures first.

Per robot: a timeline (force, abstract state, controller mode, the adapter's decisions), each
parameter's estimate at each speed mode in its 95% credible band (the Dirichlet posterior's Beta
marginal; one line for a parameter learnt at every speed alike) with the simulator's hidden truth
at each mode's speed when known, each requirement's value at each mode's estimate against its
bound with violations shaded and the posterior confidence that it holds, then the tables: the
final estimates per mode, decisions and their reasons,
conformance violations, what would be refused. Images are PNGs embedded as data URIs, so the file
opens anywhere without a network.
"""

from __future__ import annotations

import base64
import html
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from radrv.record.credible import central_interval
from radrv.record.session import RobotData, Session
from radrv.record.summary import TruthAt, decisions, mode_intervals
from radrv.runtime.instance import Instance, label
from radrv.runtime.messages import SPEED_MODES, BranchPosterior

CREDIBLE_LEVEL = 0.95
WIDTH_IN = 12.0
DPI = 100
MODE_COLOURS = {"idle": "#d9d9d9", "nominal": "#66bb6a", "compliant": "#ffca28", "mitigation": "#ab47bc",
                "hri": "#42a5f5", "autonomous": "#26a69a", "abort": "#ef5350", "home": "#9e9e9e"}
ACTION_COLOURS = {"continue": "#2e7d32", "compliant": "#f9a825", "hri": "#1565c0", "autonomous": "#00897b",
                  "abort": "#c62828"}


def _seconds(ns: Sequence[int] | np.ndarray, t0: int) -> np.ndarray:
    """Session time; what came before the world's first message is drawn at its start."""
    return np.maximum(np.asarray(ns, dtype=np.int64) - t0, 0) / 1e9


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _figure(rows: int, cols: int = 1, height_in: float = 2.0, **kw: Any) -> tuple[Any, np.ndarray]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH_IN, height_in * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes


def _grid(count: int, cols: int, height_in: float) -> tuple[Any, list[Any]]:
    """Small multiples sharing the time axis: ``count`` panels, ``cols`` a row, the rest hidden."""
    fig, axes = _figure(-(-count // cols), cols, height_in=height_in, sharex=True)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:count])


def _end_s(data: RobotData, t0: int) -> float:
    return 0.0 if data.last_ns is None else (data.last_ns - t0) / 1e9


def timeline_figure(data: RobotData, instance: Instance, t0: int) -> Any:
    """Force envelope, abstract state and controller mode over time, the decisions marked."""
    fig, axes = _figure(3, height_in=1.0, sharex=True, gridspec_kw={"height_ratios": [1.2, 2.2, 0.6]})
    force_ax, state_ax, mode_ax = axes[:, 0]
    starts, low, high = data.force.series()
    if starts:
        x = np.append(_seconds(starts, t0), (starts[-1] + data.force.width_ns - t0) / 1e9)
        low_, high_ = np.append(low, low[-1]), np.append(high, high[-1])
        force_ax.fill_between(x, low_, high_, step="post", color="#90a4ae", linewidth=0)
        force_ax.step(x, high_, where="post", color="#37474f", linewidth=0.7)
    force_ax.set_ylabel("|force| N")
    states = sorted(instance.names)
    if data.transitions:
        first = data.transitions[0]
        begin = first.stamp_ns if data.first_ns is None else data.first_ns
        end = first.stamp_ns if data.last_ns is None else data.last_ns
        xs = [begin, *(t.stamp_ns for t in data.transitions), end]
        ys = [first.src, *(t.dst for t in data.transitions)]
        ys.append(ys[-1])
        state_ax.step(_seconds(xs, t0), ys, where="post", color="#263238", linewidth=1.4)
        bad = [t for t in data.transitions if not t.conforms]
        if bad:
            state_ax.plot(_seconds([t.stamp_ns for t in bad], t0), [t.dst for t in bad], "x", color="#c62828",
                          markersize=8, label="step the model cannot make")
            state_ax.legend(loc="upper right", fontsize=7)
    state_ax.set_yticks(states, [f"{label(s)} {instance.names[s]}" for s in states], fontsize=7)
    state_ax.set_ylim(min(states) - 0.5, max(states) + 0.5)
    state_ax.invert_yaxis()
    state_ax.grid(axis="y", linewidth=0.3)
    for mode_from, mode_to, mode in mode_intervals(data):
        mode_ax.broken_barh([((mode_from - t0) / 1e9, (mode_to - mode_from) / 1e9)], (0, 1),
                            color=MODE_COLOURS.get(mode, "#000000"))
    seen_modes = dict.fromkeys(s.mode for s in data.states)
    mode_ax.set_yticks([])
    mode_ax.set_ylabel("mode", rotation=0, ha="right", va="center")
    for i, _sends in decisions(data):
        cmd = data.commands[i]
        x = max(0, cmd.stamp_ns - t0) / 1e9
        colour = ACTION_COLOURS.get(cmd.action, "#000000")
        state_ax.axvline(x, color=colour, linewidth=0.9, linestyle="--")
        state_ax.annotate(f"{cmd.action}", (x, 0), xycoords=("data", "axes fraction"), xytext=(2, 2),
                          textcoords="offset points", fontsize=7, color=colour, rotation=90, va="bottom")
    handles = [_patch(MODE_COLOURS.get(m, "#000000"), m) for m in seen_modes]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7, frameon=False,
                   title="controller mode", title_fontsize=7)
    mode_ax.set_xlabel("session time (s)")
    mode_ax.set_xlim(0, max(_end_s(data, t0), 1e-3))
    return fig


def _patch(colour: str, text: str) -> Any:
    from matplotlib.patches import Patch

    return Patch(color=colour, label=text)


Series = tuple[np.ndarray, ...]  # (stamp ns, estimate, lower, upper)


def parameter_bands(data: RobotData, level: float = CREDIBLE_LEVEL) -> dict[str, dict[str, Series]]:
    """Per parameter and speed mode (fastest first): (stamp ns, estimate, lower, upper) over the
    estimates whose belief of that mode names it; the band is the central interval of the
    parameter's Beta marginal in that mode's posterior (NaN where it has none)."""
    modes = list(dict.fromkeys(b.mode for e in data.estimates for b in e.modes))
    modes.sort(key=_mode_order)
    names = list(dict.fromkeys(p for e in data.estimates for b in e.modes for p in b.params))
    out: dict[str, dict[str, Series]] = {}
    for p in names:
        for mode in modes:
            rows = [(e.stamp_ns, b.params[p], *_marginal(b.posteriors, p))
                    for e in data.estimates for b in e.modes if b.mode == mode and p in b.params]
            if not rows:
                continue
            t, value, a, b = (np.array(col) for col in zip(*rows, strict=True))
            lower, upper = np.full(len(t), np.nan), np.full(len(t), np.nan)
            ok = (a > 0) & (b > 0)
            if ok.any():
                lower[ok], upper[ok] = central_interval(a[ok], b[ok], level)
            out.setdefault(p, {})[mode] = (t, value, lower, upper)
    return out


def _mode_order(mode: str) -> int:
    return SPEED_MODES.index(mode) if mode in SPEED_MODES else len(SPEED_MODES)


def _marginal(posteriors: Sequence[BranchPosterior], param: str) -> tuple[float, float]:
    """Beta(a, b) of one branch of the posterior that names ``param``; (0, 0) without one."""
    for post in posteriors:
        if param in post.params:
            alpha = post.alpha
            a = float(alpha[post.params.index(param)])
            return a, float(sum(alpha)) - a
    return 0.0, 0.0


def _same_series(series: dict[str, Series]) -> bool:
    """Every mode's series the same (a state learnt at every speed alike): drawn once."""
    first, *rest = series.values()
    return all(len(s[0]) == len(first[0]) and all(np.array_equal(x, y, equal_nan=True)
                                                   for x, y in zip(s, first, strict=True)) for s in rest)


def _learnt_per_mode(instance: Instance, param: str) -> bool:
    """The parameter is a branch of a dressing state, learnt at each speed apart (or unknown to the
    instance: drawn per mode, as recorded)."""
    try:
        return instance.state_of_param(param) in instance.dressing
    except (KeyError, ValueError):
        return True


def _episode_starts(data: RobotData) -> list[tuple[int, int]]:
    """(episode, first stamp it was seen) from the controller's states."""
    starts: dict[int, int] = {}
    for s in data.states:
        starts.setdefault(s.episode, s.stamp_ns)
    return sorted(starts.items())


# each speed mode's estimate: its line, its band (the nominal's as before: the browser test finds it)
ESTIMATE_COLOURS = {"nominal": ("#0d47a1", "#90caf9"), "compliant": ("#e65100", "#ffcc80")}
SHARED_COLOURS = ("#37474f", "#cfd8dc")  # a parameter every mode learns alike


def estimates_figure(data: RobotData, instance: Instance, t0: int, truth: TruthAt | None) -> Any | None:
    """Each parameter's estimate per speed mode in its credible band (one line for a parameter
    learnt at every speed alike: not of a dressing state, the same in every mode), with the hidden
    truth at each mode's speed when known."""
    bands = parameter_bands(data)
    if not bands:
        return None
    fig, axes = _grid(len(bands), 3, 1.9)
    end = _end_s(data, t0)
    # the hidden truth per episode, once: (its first stamp, at nominal speed, at compliant speed)
    truths = [(start, *truth(e)) for e, start in _episode_starts(data)] if truth is not None else []
    ordered = sorted(bands.items(), key=lambda kv: _order(kv[0]))
    legend: dict[str, Any] = {}
    for ax, (p, per_mode) in zip(axes, ordered, strict=True):
        shared = len(per_mode) > 1 and not _learnt_per_mode(instance, p) and _same_series(per_mode)
        drawn = {next(iter(per_mode)): next(iter(per_mode.values()))} if shared else per_mode
        for mode, (t, value, lower, upper) in drawn.items():
            line, band = SHARED_COLOURS if shared else ESTIMATE_COLOURS.get(mode, SHARED_COLOURS)
            which = "every speed" if shared else mode
            x = np.append(_seconds(t, t0), end)
            ax.fill_between(x, np.append(lower, lower[-1]), np.append(upper, upper[-1]), step="post",
                            color=band, alpha=0.6 if shared or mode == "nominal" else 0.45, linewidth=0,
                            label=f"{CREDIBLE_LEVEL:.0%} credible ({which})")
            ax.step(x, np.append(value, value[-1]), where="post", color=line, linewidth=1.2,
                    label=f"estimate ({which})")
        if truths:
            _truth_lines(ax, p, truths, t0, end)
        ax.set_title(f"{p}  {_branch_text(instance, p)}", fontsize=8, loc="left")
        ax.set_ylim(-0.02, 1.02)
        ax.tick_params(labelsize=7)
        for handle, text in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(text, handle)
    fig.legend(list(legend.values()), list(legend), loc="outside lower center", ncol=min(len(legend), 4),
               fontsize=7, frameon=False)
    return fig


def _order(param: str) -> tuple[str, int]:
    digits = "".join(ch for ch in param if ch.isdigit())
    return (param.rstrip("0123456789").upper(), int(digits) if digits else 0)


def _branch_text(instance: Instance, param: str) -> str:
    try:
        src = instance.state_of_param(param)
    except (KeyError, ValueError):
        return ""
    dst = next((b.dst for b in instance.branches.get(src, ()) if b.param == param), None)
    return f"{label(src)} → {label(dst)}" if dst is not None else label(src)


def _truth_lines(ax: Any, param: str, truths: list[tuple[int, dict[str, float], dict[str, float]]],
                 t0: int, end: float) -> None:
    """The hidden truth per episode: at nominal speed (dashed) and, where it differs, at compliant
    speed (dotted): what the nominal and the compliant estimate should each find."""
    xs = [*((start - t0) / 1e9 for start, _, _ in truths), end]
    nominal = [at_nominal.get(param) for _, at_nominal, _ in truths]
    compliant = [at_compliant.get(param) for _, _, at_compliant in truths]
    if any(v is None for v in nominal):
        return
    ax.step(xs, [*nominal, nominal[-1]], where="post", color="#c62828", linestyle="--", linewidth=1,
            label="truth (nominal speed)")
    if any(c is not None and abs(c - n) > 1e-12 for c, n in zip(compliant, nominal, strict=True)):
        ax.step(xs, [*compliant, compliant[-1]], where="post", color="#c62828", linestyle=":", linewidth=1.3,
                label="truth (compliant speed)")


def requirement_series(data: RobotData) -> dict[str, dict[str, dict[str, Any]]]:
    """Per speed mode (fastest first) and requirement, over the verdict sets (one per estimate):
    stamps, values (NaN: infinite), whether the bound held, the confidence that it holds (NaN
    until computed), its bound."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for vs in data.verdicts.values():
        for v in vs.verdicts:
            s = out.setdefault(v.mode, {}).setdefault(
                v.name, {"text": v.text, "bound_op": v.bound_op, "bound": v.bound,
                         "t": [], "value": [], "satisfied": [], "confidence": []})
            s["t"].append(vs.stamp_ns)
            s["value"].append(np.nan if v.value is None else v.value)
            s["satisfied"].append(v.satisfied)
            s["confidence"].append(np.nan if v.confidence is None else v.confidence)
    return {mode: out[mode] for mode in sorted(out, key=_mode_order)}


def requirements_figure(data: RobotData, t0: int) -> Any | None:
    """One row per requirement, one column per speed mode: its value at that mode's estimate
    against the bound, violations shaded, and the posterior probability that it holds."""
    series = requirement_series(data)
    if not series:
        return None
    modes = list(series)
    names = list(dict.fromkeys(name for per_mode in series.values() for name in per_mode))
    fig, grid = _figure(len(names), len(modes), height_in=2.0, sharex=True)
    end = _end_s(data, t0)
    for col, mode in enumerate(modes):
        for row, name in enumerate(names):
            ax = grid[row, col]
            s = series[mode].get(name)
            if s is None:
                ax.set_visible(False)
                continue
            _requirement_panel(ax, s, t0, end, ESTIMATE_COLOURS.get(mode, SHARED_COLOURS)[0])
            ax.set_title(f"{name} at {mode} speed: {s['text']}", fontsize=8, loc="left")
    return fig


def _requirement_panel(ax: Any, s: dict[str, Any], t0: int, end: float, colour: str) -> None:
    x = np.append(_seconds(s["t"], t0), end)
    values = np.asarray(s["value"], dtype=float)
    for i, ok in enumerate(s["satisfied"]):
        if ok is False:
            ax.axvspan(x[i], x[i + 1], color="#ffcdd2", linewidth=0)
    ax.step(x, np.append(values, values[-1]), where="post", color="#263238", linewidth=1.2, label="value")
    if s["bound"] is not None:
        ax.axhline(s["bound"], color="#c62828", linestyle="--", linewidth=1, label=f"bound {s['bound_op']}")
    conf = np.asarray(s["confidence"], dtype=float)
    if s["bound_op"] and np.isfinite(conf).any():
        twin = ax.twinx()
        twin.plot(x[:-1], conf, ".", color=colour, markersize=3, label="P(holds)")
        twin.set_ylim(-0.05, 1.05)
        twin.set_ylabel("P(holds)", fontsize=7, color=colour)
        twin.tick_params(labelsize=7, colors=colour)
    ax.tick_params(labelsize=7)


# -- the page ------------------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1240px; color: #212121; }
h1 { font-size: 1.5em; } h2 { border-bottom: 2px solid #90a4ae; margin-top: 2em; } h3 { margin-top: 1.5em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #cfd8dc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #eceff1; } td.n { text-align: right; font-variant-numeric: tabular-nums; }
img { max-width: 100%; } .meta td:first-child { font-weight: 600; }
.note { color: #607d8b; font-size: 0.85em; }
.cards { display: flex; flex-wrap: wrap; gap: 0.6em; }
.card { border: 1px solid #cfd8dc; border-radius: 6px; padding: 0.5em 0.9em; min-width: 8em; }
.card b { display: block; font-size: 1.4em; }
"""


def _e(value: Any) -> str:
    return html.escape(str(value))


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]], numeric: Sequence[int] = ()) -> str:
    cells = "".join(f"<th>{_e(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td class='n'>{_e(c)}</td>" if i in numeric else f"<td>{_e(c)}</td>"
                                    for i, c in enumerate(row)) + "</tr>" for row in rows)
    return f"<table><tr>{cells}</tr>{body}</table>"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x:.0%}"


def _cards(s: dict[str, Any]) -> str:
    m = s["mitigations"]
    items = [("attempts", s["attempts"]), ("completed", s["completions"]), ("aborts", s["aborts"]),
             ("escalations", s["escalations"]),
             ("HRI", f"{m['hri']['succeeded']}/{m['hri']['chosen']}"),
             ("autonomous", f"{m['autonomous']['succeeded']}/{m['autonomous']['chosen']}"),
             ("commands", s["commands"]), ("compliant", f"{s['time_compliant_s']:.1f} s"),
             ("conformance", s["conformance_violations"])]
    return "<div class='cards'>" + "".join(f"<div class='card'><b>{_e(v)}</b>{_e(k)}</div>"
                                           for k, v in items) + "</div>"


def _estimates_table(s: dict[str, Any]) -> str:
    """The last estimate at each speed mode beside the hidden truth at that mode's speed."""
    final: dict[str, dict[str, float]] = s["final_estimate"]
    modes = sorted(final, key=_mode_order)
    truth = {"nominal": s.get("truth"), "compliant": s.get("truth_compliant")}
    head = ["parameter"]
    for mode in modes:
        head.append(f"{mode} estimate")
        if truth.get(mode) is not None:
            head.append(f"truth at {mode} speed")
    names = sorted({p for at in final.values() for p in at}, key=_order)
    rows = []
    for p in names:
        row = [p]
        for mode in modes:
            row.append("-" if p not in final[mode] else f"{final[mode][p]:.3f}")
            at = truth.get(mode)
            if at is not None:
                row.append("-" if p not in at else f"{at[p]:.3f}")
        rows.append(row)
    return _table(head, rows, numeric=tuple(range(1, len(head))))


def _robot_section(data: RobotData, s: dict[str, Any], instance: Instance, t0: int,
                   truth: TruthAt | None) -> str:
    m = s["mitigations"]
    hri, auto = m["hri"], m["autonomous"]
    parts = [f"<h2 id='{_e(data.robot)}'>Robot {_e(data.robot)}</h2>", _cards(s)]
    parts.append(_table(["outcome", "count", "note"], [
        ["dressing attempts started", s["attempts"], ""],
        ["completed (reached the complete state)", s["completions"], ""],
        ["aborted", s["aborts"], ", ".join(f"{c} x{n}" for c, n in s["abort_causes"].items())],
        ["undetected escalations", s["escalations"], ""],
        ["HRI chosen / freed the garment", f"{hri['chosen']} / {hri['succeeded']}",
         f"success {_pct(hri['success_rate'])}"],
        ["autonomous recovery chosen / succeeded", f"{auto['chosen']} / {auto['succeeded']}",
         f"success {_pct(auto['success_rate'])}, {auto['attempts']} attempts"],
        ["commands issued (decisions)", f"{s['commands']} ({sum(s['decisions'].values())})",
         ", ".join(f"{a} x{n}" for a, n in s["decisions"].items())],
        ["time in compliant mode", f"{s['time_compliant_s']:.1f} s", f"{_pct(s['compliant_share'])} of "
         f"{s['duration_s']:.1f} s"],
    ], numeric=(1,)))
    parts.append("<h3>Timeline</h3>")
    timeline = _png(timeline_figure(data, instance, t0))
    parts.append(f"<img alt='timeline of {_e(data.robot)}' src='{timeline}'>")
    parts.append("<h3>Decisions</h3>")
    chosen = [(data.commands[i], sends) for i, sends in decisions(data)]
    rows = [[f"{(c.stamp_ns - t0) / 1e9:.2f}", c.seq, c.action, f"{c.speed_scale:g}", sends, c.reason]
            for c, sends in chosen]
    parts.append(_table(["t (s)", "seq", "action", "speed", "sent", "reason"], rows, numeric=(0, 1, 3, 4))
                 if rows else "<p class='note'>no commands</p>")
    est = estimates_figure(data, instance, t0, truth)
    parts.append("<h3>Estimates</h3>")
    if est is not None:
        parts.append(f"<img alt='estimates of {_e(data.robot)}' src='{_png(est)}'>")
        parts.append(_estimates_table(s))
    else:
        parts.append("<p class='note'>no estimates</p>")
    req = requirements_figure(data, t0)
    parts.append("<h3>Requirements</h3>")
    if req is not None:
        parts.append("<p class='note'>one column per speed mode, each at that mode's estimate (what the "
                     "robot would face dressing at that speed); shaded: the bound is violated at the "
                     "estimate; dots: the posterior probability that it holds</p>")
        parts.append(f"<img alt='requirements of {_e(data.robot)}' src='{_png(req)}'>")
    else:
        parts.append("<p class='note'>no verdicts</p>")
    parts.append("<h3>Conformance</h3>")
    if data.conformance:
        rows = [[f"{(c.stamp_ns - t0) / 1e9:.2f}", c.seq, f"{label(c.src)} → {label(c.dst)}",
                 ", ".join(label(e) for e in c.expected) or "nothing", c.cause] for c in data.conformance]
        parts.append(_table(["t (s)", "transition", "step", "the model expected", "cause"], rows,
                            numeric=(0, 1)))
    else:
        parts.append("<p class='note'>every observed step is one the verified model can make</p>")
    return "\n".join(parts)


def render_html(session: Session, summary: dict[str, Any], instance: Instance,
                truth: TruthAt | None = None) -> str:
    """The whole page."""
    t0 = session.start_ns
    meta = [["file", summary["file"]], ["messages", summary["messages"]],
            ["duration", f"{summary['duration_s']:.1f} s (session time)"],
            ["configuration", f"{summary['config']['source']} (sha256 {summary['config']['sha256'] or '-'})"],
            ["model", f"{summary['model']['path']} (hash {summary['model']['hash']})"]]
    meta += [[f"simulation {k}", v] for k, v in summary["simulation"].items()]
    body = [f"<h1>radrv session report: {_e(session.path.name)}</h1>",
            "<table class='meta'>" + "".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in meta)
            + "</table>",
            "<p>" + " · ".join(f"<a href='#{_e(r)}'>{_e(r)}</a>" for r in session.robots) + "</p>"]
    for data, s in zip(session.robots.values(), summary["robots"], strict=True):
        body.append(_robot_section(data, s, instance, t0, truth))
    body.append("<h2>Rejected messages</h2>")
    if session.rejected_count or summary["service_rejected"] or summary["service_dropped"]:
        rows = [[f"{(r.log_time_ns - session.first_log_ns) / 1e9:.3f}", r.key, r.reason]
                for r in session.rejected]
        total = sum(session.rejected_count.values())
        listed = f" (the first {len(rows)} listed)" if len(rows) < total else ""
        body.append(f"<p>{total} recorded payloads this radrv refuses{listed}</p>")
        if rows:
            body.append(_table(["recorded at (s)", "key", "why"], rows, numeric=(0,)))
        for which in ("service_rejected", "service_dropped"):
            if summary[which]:
                body.append(_table([which.replace("_", " "), "samples"], list(summary[which].items()),
                                   numeric=(1,)))
    else:
        body.append("<p class='note'>none: every recorded payload decodes as the services decode it</p>")
    body.append("<h2>Summary (as <code>radrv report --json</code>)</h2>")
    body.append(f"<pre>{_e(json.dumps(summary, indent=1))}</pre>")
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            f"<title>radrv report: {_e(session.path.name)}</title><style>{_STYLE}</style></head>"
            "<body>\n" + "\n".join(body) + "\n</body></html>\n")


def write_report(session: Session, summary: dict[str, Any], instance: Instance, output: str | Path,
                 truth: TruthAt | None = None) -> Path:
    """Render and write atomically: a half-written report never replaces a good one."""
    out = Path(output)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(render_html(session, summary, instance, truth), encoding="utf-8")
    tmp.replace(out)
    return out
