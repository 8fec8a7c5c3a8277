"""Reporting: tables beside the paper's numbers, and matplotlib figures."""
