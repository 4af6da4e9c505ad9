"""The report: `build.build_report` writes reports/index.html + report.md + figures. What every section
shares (escaping Markdown tables, the number formatter, the seeds' published numbers) is
`reconbench.tables`, outside this package, so the families and their evaluate stages import it
without reaching up into the report."""
