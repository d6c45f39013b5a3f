"""``lhlink analyze --report FILE.html``: the analysis as one self-contained HTML page.

Results in, HTML text out: Tables II and III, the accuracy table, Fig. 6, each aligned log's
track and error over time, the quality score where there is one, and how each figure was
obtained (the files, the estimator, the offsets and transforms the alignment found). The
page asks the network for nothing: its style is inline and its figures are PNG ``data:``
URIs, so it opens the same offline, attached to a mail or years later. Its contents list
names each table and image by id (``data-kind`` says which), so a reader, or a test, can
check that each is there.
"""
from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from lhlink.protocol import recording

from . import figures
from .core import quality as quality_core
from .core.alignment import DELTA_MAX_M, EKF_GAP_HOLD_S, EKF_GAP_S, OFFSET_RANGE_MS
from ..estimate.registry import ONBOARD, Estimator
from .folders import FileResult, FolderResult

STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 75em; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.6em; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #eee; }
caption { text-align: left; font-weight: bold; padding: 0.3em 0; }
figure { margin: 1em 0 2em; }
img { max-width: 100%; }
.note { color: #555; }
"""

@dataclass
class _Page:
    """The page as it is built: its body, and its contents (id, kind, title) in order."""

    body: list[str] = field(default_factory=list)
    contents: list[tuple[str, str, str]] = field(default_factory=list)
    ids: set[str] = field(default_factory=set)

    def new_id(self, *words: str) -> str:
        base = re.sub(r"[^A-Za-z0-9_-]+", "-", "-".join(words)).strip("-") or "item"
        found, k = base, 1
        while found in self.ids:
            k += 1
            found = f"{base}-{k}"
        self.ids.add(found)
        return found

    def add(self, text: str) -> None:
        self.body.append(text)

    def table(self, key: str, title: str, head: list[str], rows: list[list], note: str = "") -> None:
        ident = self.new_id(key)
        self.contents.append((ident, "table", title))
        cells = "".join(f"<th>{_e(h)}</th>" for h in head)
        out = [f'<table id="{ident}"><caption>{_e(title)}</caption><thead><tr>{cells}</tr></thead>'
               "<tbody>"]
        for row in rows:
            out.append("<tr>" + "".join(_cell(v) for v in row) + "</tr>")
        out.append("</tbody></table>")
        if note:
            out.append(f'<p class="note">{_e(note)}</p>')
        self.add("".join(out))

    def image(self, key: str, title: str, png: bytes | None) -> None:
        if png is None:
            self.add(f'<p class="note">{_e(title)}: nothing to draw.</p>')
            return
        ident = self.new_id(key)
        self.contents.append((ident, "img", title))
        data = base64.b64encode(png).decode("ascii")
        self.add(f'<figure><img id="{ident}" alt="{_e(title)}" src="data:image/png;base64,{data}">'
                 f"<figcaption>{_e(title)}</figcaption></figure>")


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _num(value, spec: str = ".4f") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value, spec)


def _cell(value) -> str:
    if isinstance(value, tuple):  # (number, format)
        return f'<td class="n">{_e(_num(*value))}</td>'
    if isinstance(value, int):
        return f'<td class="n">{value}</td>'
    return f"<td>{_e(value)}</td>"


def _aligned(results: list[FolderResult]) -> list[tuple[FolderResult, FileResult]]:
    return [(r, f) for r in results for f in r.files if f.alignment is not None]


def _tables(page: _Page, results: list[FolderResult]) -> None:
    page.add("<h2>Tables</h2>")
    page.table("table-2", "Table II: recordings", ["folder", "files", "duration [s]"],
               [[r.name, len(r.files), (r.duration_s, ".1f")] for r in results])
    rows = []
    for r in results:
        p, m = r.precision, r.mocap_precision
        if p is None:
            continue
        rows.append([r.name, (p.freq_mean_hz, ".2f"), (p.freq_std_hz, ".2f"), (p.per_s, ".1f"),
                     (p.jitter_mm, ".3f"), p.samples, (m.jitter_mm if m else None, ".3f"),
                     "stationary" if r.stationary else "moving: jitter not meaningful"])
    page.table("table-3", "Table III: sample frequency and precision (jitter)",
               ["folder", "freq mean [Hz]", "freq std [Hz]", "estimates per s", "jitter [mm]",
                "samples", "mocap jitter [mm]", "track"], rows)
    rows = []
    for r in results:
        if r.stationary:
            rows.append([r.name, "stationary: not aligned (the frame transform is not "
                                 "identifiable; see the jitter in Table III)", *[""] * 7])
            continue
        for f in r.files:
            if f.accuracy is not None:
                a, o = f.accuracy, f.alignment.offsets_ms
                rows.append([f"{r.name}/{f.name}", a.n, (a.mean_m, ".4f"), (a.rms_m, ".4f"),
                             (a.median_m, ".4f"), (a.p95_m, ".4f"), (a.max_m, ".4f"),
                             (o[0], "+.2f"), (o[1], "+.2f")])
        if r.accuracy is not None and sum(f.accuracy is not None for f in r.files) > 1:
            a = r.accuracy
            rows.append([f"{r.name} (all)", a.n, (a.mean_m, ".4f"), (a.rms_m, ".4f"),
                         (a.median_m, ".4f"), (a.p95_m, ".4f"), (a.max_m, ".4f"), "", ""])
    page.table("accuracy", "Accuracy after spatiotemporal alignment",
               ["file", "points", "mean [m]", "RMS [m]", "median [m]", "p95 [m]", "max [m]",
                "start offset [ms]", "end offset [ms]"], rows)


def _figures(page: _Page, results: list[FolderResult]) -> None:
    page.add("<h2>Figures</h2>")
    page.image("fig-6", "Fig. 6: Euclidean error of every aligned point, one box per folder",
               figures.accuracy_boxplot(results))
    for r, f in _aligned(results):
        page.add(f"<h3>{_e(r.name)}/{_e(f.name)}</h3>")
        page.image(f"track-{r.name}-{f.name}",
                   f"{r.name}/{f.name}: aligned track (x, y, z) over the motion capture, and the "
                   "error over time", figures.aligned_track(r, f))
        if f.quality:
            _quality(page, r, f)
    unaligned = [f"{r.name}/{f.name}" for r in results for f in r.files if f.alignment is None]
    if unaligned:
        page.add(f'<p class="note">Not aligned, so no track: {_e(", ".join(unaligned))} '
                 "(stationary, or missing motion capture or sync events; see the problems "
                 "below).</p>")


def _quality(page: _Page, r: FolderResult, f: FileResult) -> None:
    q = f.quality
    share = q.get("share_over_5cm", {})
    rows = [["ROC AUC of the quality score for errors over 5 cm", (q.get("auc_score"), ".3f")],
            ["ROC AUC of delta for errors over 5 cm", (q.get("auc_delta"), ".3f")],
            ["share of errors over 5 cm", (share.get("all"), ".3f")],
            [f"... after rejecting the worst {quality_core.REJECT_SHARE:.0%} by the score",
             (share.get("reject10_score"), ".3f")],
            [f"... after rejecting the worst {quality_core.REJECT_SHARE:.0%} by delta",
             (share.get("reject10_delta"), ".3f")]]
    if q.get("gated") is not None:
        rows.append(["estimates dropped by the quality gate", q["gated"]])
    page.table(f"quality-{r.name}-{f.name}", f"{r.name}/{f.name}: quality score",
               ["figure", "value"], rows,
               "" if share.get("all") else "No aligned error over 5 cm: no AUC to give.")


def _swarms(page: _Page, swarms: dict) -> None:
    for given, pairs in swarms.items():
        page.table(f"swarm-{given}", f"Swarm {given}: separation of each pair",
                   ["pair", "log", "true min [m]", "estimated min [m]",
                    "closer than estimated by up to [m]"],
                   [[f"{p.a} - {p.b}", log, (p.true_min_m, ".3f"), (p.estimated_min_m, ".3f"),
                     (max(p.worst_underestimate_m, 0.0), ".4f")] for log, p in pairs],
                   "" if pairs else "no pair of aligned flights")


def _method(page: _Page, results: list[FolderResult], estimator: Estimator,
            quality_gate: float | None) -> None:
    page.add('<h2 id="method">How each figure was obtained</h2>')
    page.ids.add("method")
    lo, hi = OFFSET_RANGE_MS
    gate = (f" Estimates whose quality score is above {quality_gate:g} mm were dropped before "
            "every figure (the --quality-gate)." if quality_gate is not None else "")
    items = [
        f"Estimates: {estimator.help} (estimator {estimator.name!r}).{gate}",
        "Table II: the files analysed per folder; duration: each file's motion-capture span (its "
        "LED window, or its estimates' span, where there is no motion capture), summed.",
        "Table III: every estimate of each whole log, the folder's files pooled. Frequency: mean "
        "and standard deviation of 1/dt between consecutive estimates (the paper's figure); "
        "estimates per s: their count over the log's span. Jitter (eq. 15): RMS of the distance "
        "between consecutive estimates; the motion capture's the same over its frames, a "
        "difference that involves a frame without a fix skipped. Meaningful when stationary.",
        "Accuracy: the clocks are synchronised by the log's activeMarkerModeChanged events (the "
        "LEDs on and off) and the motion capture's first and last frames, the Crazyflie's times "
        f"rescaled onto the motion capture's (eq. 12), the start and end offsets searched from "
        f"{lo:+g} to {hi:+g} ms, coarse to fine, for the least mean error; the motion capture "
        "interpolated at the estimates' times (eq. 13); a point is valid inside the LED window "
        f"where the motion capture has a fix, for the crossing beam while its delta is below "
        f"{DELTA_MAX_M:g} m, for the EKF outside a gap of more than {EKF_GAP_S:g} s in the "
        f"sweep angles and the {EKF_GAP_HOLD_S:g} s after it; the rigid transform from the "
        "Lighthouse to the motion-capture frame is fitted to the valid points (Arun et al., eq. "
        "14); the error is each valid point's Euclidean distance (eq. 16): mean, RMS "
        "(the root of the mean square, evo's rmse), median, 95th percentile, maximum. "
        "Stationary folders are not aligned: a still track pins no rotation down.",
        "Fig. 6: the errors of every valid point of a folder, one box each; the whiskers reach "
        "the minimum and maximum.",
        "Tracks: x, y and z of the aligned estimates over the motion capture, then each valid "
        "point's error, on the motion capture's clock.",
        "Quality score (onboard crossing beam, with the folder's system-config.yaml): how far "
        "the four sensors' crossing points are from the deck's layout plus how far the deck's "
        "motion between the sweeps moved the estimate, mm; its ROC AUC and the firmware's "
        f"delta's for aligned errors over {quality_core.LARGE_ERROR_M * 100:g} cm, and the "
        f"share of such errors left after rejecting the worst "
        f"{quality_core.REJECT_SHARE:.0%} by each.",
    ]
    page.add("<ul>" + "".join(f"<li>{_e(item)}</li>" for item in items) + "</ul>")
    rows = []
    for r in results:
        for f in r.files:
            log = r.path / f.name
            mocap = recording.mocap_for(log)
            row = [f"{r.name}/{f.name}", str(log), str(mocap) if f.mocap is not None else
                   "none", f.series.kind, len(f.series)]
            a = f.alignment
            if a is None:
                rows.append(row + ["not aligned", "", "", "", ""])
                continue
            angles = Rotation.from_matrix(a.rotation).as_euler("ZYX", degrees=True)
            rows.append(row + [(a.offsets_ms[0], "+.2f"), (a.offsets_ms[1], "+.2f"),
                               " ".join(f"{v:+.3f}" for v in angles),
                               " ".join(f"{v:+.4f}" for v in np.asarray(a.translation)),
                               f"{int(a.valid.sum())} of {len(a.valid)}"])
    page.table("provenance", "Files, estimates and what the alignment found",
               ["file", "log", "motion capture", "estimates", "count", "start offset [ms]",
                "end offset [ms]", "rotation z, y, x [deg]", "translation [m]",
                "valid points of the window"], rows,
               "The rotation and translation take the Lighthouse frame to the motion "
               "capture's (intrinsic z-y-x Euler angles).")


def html_report(results: list[FolderResult], estimator: Estimator = ONBOARD,
                quality_gate: float | None = None, swarms: dict | None = None,
                notes: list[str] = (), command: str | None = None,
                version: str | None = None) -> str:
    """The page for ``results`` (``swarms``: ``{folder: [(log, Separation)]}``; ``notes``:
    what the analysis left out on purpose, and why; ``command``, ``version``: what made it,
    shown at the top)."""
    page = _Page()
    files = sum(len(r.files) for r in results)
    made = " ".join(x for x in (version and f"by {version}",
                                command and f"with: {command}") if x)
    _tables(page, results)
    if swarms:
        _swarms(page, swarms)
    _figures(page, results)
    _method(page, results, estimator, quality_gate)
    problems = [p for r in results for p in r.problems]
    for ident, title, lines in (("problems", "Problems", problems),
                                ("left-out", "Left out", list(notes))):
        if lines:
            page.ids.add(ident)
            page.add(f'<h2 id="{ident}">{title}</h2><ul>'
                     + "".join(f"<li>{_e(line)}</li>" for line in lines) + "</ul>")
    contents = "".join(f'<li><a href="#{ident}" data-kind="{kind}">{_e(title)}</a></li>'
                       for ident, kind, title in page.contents)
    head = (f"<h1>Lighthouse positioning: accuracy and precision</h1>"
            f"<p>{len(results)} folder{'s' * (len(results) != 1)}, {files} "
            f"log{'s' * (files != 1)}, estimator {_e(estimator.name)}"
            + (f"; made {_e(made)}" if made else "") + "</p>"
            f'<nav id="contents"><h2>Contents</h2><ul>{contents}'
            '<li><a href="#method">How each figure was obtained</a></li></ul></nav>')
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>lhlink analyze: {_e(', '.join(r.name for r in results))}</title>"
            f"<style>{STYLE}</style></head><body>{head}{''.join(page.body)}</body></html>\n")
