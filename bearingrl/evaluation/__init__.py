"""Evaluation: the fixed evaluation set, metrics, tables, figures and animations."""
