"""DVC stage `report`: reports/index.html + reports/report.md + reports/figures/."""

from reconbench.pipeline import stage
from reconbench.report.build import build_report

with stage("report") as s:
    out = build_report(s.root, s.params)
    s.tracker.log_artifact(out / "index.html", "report")
    s.tracker.log_artifact(out / "report.md", "report")
    s.tracker.log_artifact(out / "figures", "report/figures")
    print(f"[report] {out / 'index.html'}")
