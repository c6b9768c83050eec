"""Figures and reports; matplotlib is imported only under this package."""
