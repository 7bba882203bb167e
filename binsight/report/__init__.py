"""The validation report: tables, contact sheets and curves in REPORT/index.html."""
