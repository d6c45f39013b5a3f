"""``lhlink analyze --report FILE.html`` as a reader meets it: every table and image its contents
list names is on the page, the figures are inline PNGs, and nothing is fetched from the network."""
from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser

import pytest

from support import folder_of_files, present
from lhlink.cli.main import main
from references import ACCURACY

PNG = b"\x89PNG\r\n\x1a\n"
EXTERNAL = re.compile(r"^\s*(https?:|//)", re.I)


class Page(HTMLParser):
    """Each element with an id (tag, attributes), the contents list's entries, the rows of each
    table, every URL-bearing attribute, and the style text."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.by_id: dict[str, tuple[str, dict]] = {}
        self.contents: list[tuple[str, str | None]] = []  # (target id, data-kind)
        self.rows: dict[str, list[list[str]]] = {}
        self.urls: list[tuple[str, str, str]] = []  # (tag, attribute, value)
        self.styles: list[str] = []
        self.tags: list[str] = []
        self._stack: list[str] = []
        self._nav = self._table = None
        self._row: list[str] | None = None
        self._cell: list[str] | None = None
        self._in_style = False
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        if "id" in a:
            assert a["id"] not in self.by_id, f"id {a['id']} twice"
            self.by_id[a["id"]] = (tag, a)
        for name in ("src", "href", "action", "data", "poster", "srcset", "background"):
            if name in a:
                self.urls.append((tag, name, a[name]))
        if "style" in a:
            self.styles.append(a["style"])
        if tag == "nav" and a.get("id") == "contents":
            self._nav = True
        if tag == "a" and self._nav:
            self.contents.append((a["href"].removeprefix("#"), a.get("data-kind")))
        if tag == "table":
            self._table = a.get("id")
            self.rows[self._table] = []
        if tag == "tr" and self._table is not None and "tbody" in self._stack:
            self._row = []
        if tag == "td" and self._row is not None:
            self._cell = []
        if tag == "style":
            self._in_style = True
        if tag not in ("img", "meta", "br"):
            self._stack.append(tag)

    def handle_endtag(self, tag):
        if self._stack and self._stack[-1] == tag:
            self._stack.pop()
        if tag == "nav":
            self._nav = None
        if tag == "td" and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        if tag == "tr" and self._row is not None:
            self.rows[self._table].append(self._row)
            self._row = None
        if tag == "table":
            self._table = None
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_style:
            self.styles.append(data)


def check_page(text: str, filled: bool = True) -> Page:
    """The page holds what it lists (each table with rows, if ``filled``), and asks the network
    for nothing."""
    page = Page(text)
    listed = [(target, kind) for target, kind in page.contents if kind]
    assert listed, "the contents list names no table or image"
    for target, kind in listed:
        assert target in page.by_id, f"contents name #{target}, which the page lacks"
        tag, attrs = page.by_id[target]
        assert tag == kind, (target, tag, kind)
        if kind == "img":
            src = attrs["src"]
            assert src.startswith("data:image/png;base64,"), target
            assert base64.b64decode(src.split(",", 1)[1], validate=True)[:8] == PNG, target
        elif filled:
            assert page.rows[target], f"table #{target} has no rows"
    for target, _ in page.contents:
        assert target in page.by_id, target
    # nothing from the network: no external URL, no script or stylesheet link, no CSS import
    for tag, name, value in page.urls:
        assert not EXTERNAL.match(value), (tag, name, value)
        assert value.startswith("data:" if name == "src" else "#"), (tag, name, value)
    assert not {"script", "link", "iframe", "object", "embed", "base"} & set(page.tags)
    for style in page.styles:
        assert "@import" not in style.lower()
        assert all(u.lower().startswith("data:") for u in
                   re.findall(r"url\(\s*['\"]?([^'\")]*)", style, re.I)), style
    return page


def _analyze(tmp_path, folders, *extra):
    report, out = tmp_path / "report.html", tmp_path / "r.json"
    code = main(["analyze", *map(str, folders), "--report", str(report), "--json", str(out),
                 *extra])
    return code, report, json.loads(out.read_text())["folders"]


def _accuracy_row(page: Page, key: str) -> list[str]:
    return next(row for row in page.rows["accuracy"] if row[0] == key)


def test_report_of_a_simulated_sweep_holds_every_table_and_figure(swept_folder, tmp_path):
    _, folder = swept_folder
    code, report, folders = _analyze(tmp_path, [folder])
    assert code == 0
    page = check_page(report.read_text(encoding="utf-8"))
    name = folder.name
    kinds = dict(page.contents)
    assert {"table-2": "table", "table-3": "table", "accuracy": "table", "fig-6": "img",
            f"track-{name}-log00": "img", f"quality-{name}-log00": "table",
            "provenance": "table"}.items() <= kinds.items()
    figures = folders[name]["files"]["log00"]
    row = _accuracy_row(page, f"{name}/log00")
    assert row[1:7] == [str(figures["n"])] + [f"{figures[k]:.4f}" for k in
                                               ("mean_m", "rms_m", "median_m", "p95_m", "max_m")]
    # how it was obtained: the files, the estimator and the offsets the alignment found
    (how,) = [r for r in page.rows["provenance"] if r[0] == f"{name}/log00"]
    assert how[1] == str(folder / "log00") and how[2] == str(folder / "mocap00.npy")
    assert how[5:7] == [f"{v:+.2f}" for v in figures["offsets_ms"]]
    assert "onboard" in report.read_text()
    # an existing report is not overwritten unasked, and is with --force
    before = report.read_bytes()
    assert main(["analyze", str(folder), "--report", str(report)]) == 2
    assert report.read_bytes() == before
    assert main(["analyze", str(folder), "--report", str(report), "--force"]) == 0


def test_report_escapes_what_it_shows(tmp_path):
    from lhlink.analysis.folders import FolderResult
    from lhlink.analysis.report import html_report
    nasty = FolderResult('<img src="http://x/y.png">', tmp_path,
                         problems=['<script src="//x.js"></script> & more'])
    text = html_report([nasty], notes=["left out <x>: no logNN files"], command="lhlink '<b>'")
    page = check_page(text, filled=False)
    assert '<script src="//x.js">' not in text and "&lt;script" in text
    assert page.rows["table-2"] == [['<img src="http://x/y.png">', "0", "0.0"]]
    assert "problems" in page.by_id and "left out &lt;x&gt;" in text


@pytest.mark.dataset
def test_report_of_the_dataset_files_holds_every_table_and_figure(tmp_path):
    keys = [k for k in ("lh2_crossingBeam_flight/log01", "lh2_kalman_flight/log01")
            if k in present(ACCURACY)]
    if not keys:
        pytest.skip("no lh2 flight with a reference figure in this dataset")
    folders = [folder_of_files(tmp_path / str(i), [k]) for i, k in enumerate(keys)]
    code, report, figures = _analyze(tmp_path, folders)
    assert code == 0
    page = check_page(report.read_text(encoding="utf-8"))
    ids = dict(page.contents)
    assert ids.get("fig-6") == "img"
    for key, folder in zip(keys, folders):
        name, log = folder.name, key.split("/")[1]
        assert ids.get(f"track-{name}-{log}") == "img"
        f = figures[name]["files"][log]
        ref = ACCURACY[key]
        assert abs(f["n"] - ref.points) <= 0.01 * ref.points
        row = _accuracy_row(page, f"{name}/{log}")
        assert row[2:4] == [f"{f['mean_m']:.4f}", f"{f['rms_m']:.4f}"]
        # the crossing beam's quality score is there; the EKF has none
        assert (f"quality-{name}-{log}" in ids) == ("crossingBeam" in key)
