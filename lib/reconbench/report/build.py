"""The report stage: one Markdown + one self-contained HTML report comparing everything.

Sections: run summary, camera poses (SfM vs ground truth), then one section per model family
(each family's `report.section(metrics, ctx, fig_dir) -> markdown`), where the time went (each stage's MLflow
run: report.stage_times), then data credits.
Figures are matplotlib PNGs under reports/figures/<section>/, linked from report.md and inlined
(base64) into index.html so it opens offline with no external assets.

The HTML page is the jinja2 template templates/report.html.j2 with autoescaping on; each section's
Markdown reaches it as HTML that Python-Markdown made from text in which every user-named string was
escaped (reconbench.tables), so a scene, source, run or path name can never become markup.
"""

from __future__ import annotations

import base64
import json
import re
import time
from pathlib import Path
from typing import Any

import markdown
from jinja2 import Environment, FileSystemLoader, select_autoescape
from markupsafe import Markup

from reconbench.atomic import atomic_dir, atomic_path
from reconbench.families import FAMILIES, StageContext, family_module
from reconbench.tables import esc, esc_code, md_table
from reconbench.report.stage_times import stage_times_section
from reconbench.scene import list_scenes
from reconbench.tracking import git_commit

CREDITS = """\
Real data (read from `../shared/data`, never redistributed): Strecha et al., CVPR 2008 (fountain-P11,
Herz-Jesus-P8; EPFL CVLab via openMVG); Seitz et al., CVPR 2006 (Middlebury multi-view, templeSparseRing);
Scharstein & Szeliski, CVPR 2003 (Middlebury stereo, cones); NYU Depth v2 and SUN RGB-D (via Open3D test
data); Image Matching Challenge 2021 / YFCC100M (Sacre Coeur, via hloc); Du et al., Remote Sensing 2019
(AdTree laser scans). Published numbers are from the seed documents (`../shared/reference/published.yaml`),
measured on other data and hardware: context, not targets."""

def load_metrics(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def summary_section(root: Path, params: dict[str, Any]) -> str:
    by_kind: dict[str, list] = {}
    for sc in list_scenes(root / "data" / "scenes"):
        by_kind.setdefault(sc.info.kind, []).append(sc)
    rows = []
    for kind, scenes in by_kind.items():
        if len(scenes) > 6:  # procedural sets (trees, tabletops): one row per set
            sc = scenes[0]
            rows.append([f"{len(scenes)} scenes ({scenes[0].name} ... {scenes[-1].name})", kind,
                         f"{len(sc.image_paths())} each", "yes" if sc.info.has_gt_cameras else "no",
                         sc.info.provenance[:80]])
            continue
        for sc in scenes:
            rows.append([sc.name, sc.info.kind, len(sc.image_paths()), "yes" if sc.info.has_gt_cameras else "no",
                         sc.info.provenance[:80]])
    return "\n".join([
        "# reconbench report", "",
        f"Profile `{esc_code(params.get('profile'))}`, seed {esc(params.get('seed', 0))}, git commit "
        f"`{git_commit(root)[:10]}`, written {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.", "",
        "## Scenes", "", *md_table(["scene", "kind", "images", "GT cameras", "provenance"], rows), ""])


def build_sections(root: Path, params: dict[str, Any], fig_root: Path) -> list[str]:
    from reconbench.poses.report import section as poses_section

    sections = [summary_section(root, params)]
    poses = load_metrics(root / "reports" / "metrics" / "poses.json")
    if poses is not None:
        sections.append(poses_section(poses, root / "data" / "poses", fig_root / "poses", root))
    from reconbench.reconstruct.report import section as captures_section

    captures = captures_section(root / "data" / "reconstructions", fig_root / "scenes")
    if captures:
        sections.append(captures)
    for fam in params.get("families", []) or []:
        if fam not in FAMILIES:
            raise ValueError(f"params families: unknown family {fam!r}; registered: {sorted(FAMILIES)}")
        ctx = StageContext(root=root, family=fam, seed=int(params.get("seed", 0)))
        metrics = load_metrics(ctx.metrics_file)
        if metrics is None:
            continue
        sections.append(family_module(fam, "report").section(metrics, ctx, fig_root / fam))
    times = stage_times_section(root)
    if times:
        sections.append(times)
    sections.append("## Data credits\n\n" + CREDITS + "\n")
    return sections


def inline_images(html: str, fig_dir: Path) -> str:
    """Replace <img src="figures/..."> with base64 data URIs so the HTML is self-contained."""

    def repl(m: re.Match) -> str:
        p = fig_dir / m.group(1)
        if not p.is_file():
            return m.group(0)
        data = base64.b64encode(p.read_bytes()).decode()
        return f'src="data:image/png;base64,{data}"'

    return re.sub(r'src="figures/([^"]+\.png)"', repl, html)


def render_html(sections_md: list[str], params: dict[str, Any], commit: str, fig_dir: Path) -> str:
    """index.html from the report template (autoescaped); each Markdown section becomes HTML first."""
    env = Environment(loader=FileSystemLoader(Path(__file__).parent / "templates"),
                      autoescape=select_autoescape(["html", "j2"]), keep_trailing_newline=True)
    sections = [Markup(inline_images(markdown.markdown(md, extensions=["tables", "fenced_code"]), fig_dir))
                for md in sections_md]
    return env.get_template("report.html.j2").render(sections=sections, profile=params.get("profile"),
                                                     commit=commit[:10])


def build_report(root: Path, params: dict[str, Any]) -> Path:
    """Write reports/report.md, reports/index.html and reports/figures/; returns reports/."""
    out = root / "reports"
    with atomic_dir(out / "figures") as fig_root:
        sections = build_sections(root, params, fig_root)
        md = "\n\n".join(sections)
        html = render_html(sections, params, git_commit(root), fig_root)
    # figures are in place now; the documents follow (each atomically)
    with atomic_path(out / "report.md") as tmp:
        tmp.write_text(md)
    with atomic_path(out / "index.html") as tmp:
        tmp.write_text(html)
    return out
