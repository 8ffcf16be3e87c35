"""Presentation: console reports, figures, the paper study report."""
