"""vppsim.report: figures and the HTML report (the only package that imports matplotlib, on the Agg canvas)."""

from vppsim.report.build import ReportInputError, collect_run_files, load_run, make_report

__all__ = ["ReportInputError", "collect_run_files", "load_run", "make_report"]
