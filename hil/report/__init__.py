"""Flight reports: figures, HTML page and JSON summary, all pure functions of a record."""

from hil.report.report import ReportError, ReportPaths, write_report
from hil.report.summary import format_summary, path_length_m, summarize

__all__ = ["ReportError", "ReportPaths", "format_summary", "path_length_m", "summarize", "write_report"]
