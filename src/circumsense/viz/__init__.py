"""Figures (matplotlib) and viewer logging (rerun, optional extra). Nothing outside viz imports it."""
