"""The report: `build.build_report` writes reports/index.html + report.md + figures; `tables` holds what
every section shares (escaping Markdown tables, the number formatter, the seeds' published numbers).
Kept import-free so a family's evaluate stage can use `tables` without loading the report builder."""
