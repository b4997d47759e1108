"""Plots and HTML reports: ``build_report(folder)`` writes an offline, interactive ``report.html``."""
from .page import ReportLimits, build_report

__all__ = ["build_report", "ReportLimits"]
