"""The report never turns a user-named string into markup: hostile names, provenance texts, paths and
error reasons in every field a user can set come out as text in reports/index.html."""

import json
from html.parser import HTMLParser
from pathlib import Path

from reconbench.report.build import build_report
from reconbench.tables import esc, md_table
from reconbench.scene import SceneInfo, write_scene_info

HOSTILE = ["<script>alert(1)</script>", "<img src=x onerror=alert(1)>", '"><svg onload=alert(2)>',
           "[click](javascript:alert(3))", "a|b*c_d`e"]


class Elements(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags, self.attrs = [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [(tag, k, v or "") for k, v in attrs]


def _hostile_repo(root: Path) -> None:
    for i, text in enumerate(HOSTILE):
        d = root / "data" / "scenes" / f"scene{i}"
        (d / "images").mkdir(parents=True)
        write_scene_info(d, SceneInfo(name=f"scene{i}", kind="images", provenance=f"{text} from /photos/{text}/"))
    metrics = root / "reports" / "metrics"
    metrics.mkdir(parents=True)
    (metrics / "poses.json").write_text(json.dumps({"scenes": {
        text: {"status": "failed", "reason": f"{text}: no pairs", "num_registered": 0, "num_images": 3}
        for text in HOSTILE}}))


def test_report_html_has_no_element_or_attribute_from_hostile_strings(tmp_path):
    _hostile_repo(tmp_path)
    out = build_report(tmp_path, {"profile": "<b>tiny</b>", "seed": 0, "families": []})
    html = (out / "index.html").read_text()
    for needle in ("<script", "<img src=x", "<svg", "<b>tiny", "onerror=alert(1)>"):
        assert needle not in html, needle
    # "onerror" and "javascript:" survive only as escaped text inside elements, never as markup
    p = Elements()
    p.feed(html)
    assert not {"script", "svg"} & set(p.tags)
    assert all(not k.startswith("on") for _, k, _ in p.attrs)
    assert all(not v.startswith("javascript") for _, k, v in p.attrs if k in ("href", "src"))
    # the text is still there, escaped, for a reader to see
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    md = (out / "report.md").read_text()
    assert "&lt;img src=x onerror=alert(1)&gt;" in md


def test_md_table_escapes_cells_but_keeps_numbers():
    lines = md_table(["name", "F1"], [["x|y<z>", 0.25], [esc("*bold*"), None]])
    assert lines[2] == "| x\\|y&lt;z&gt; | 0.250 |"
    assert lines[3] == "| \\*bold\\* | n/a |"
