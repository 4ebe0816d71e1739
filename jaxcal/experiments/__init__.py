"""Experiments: ``python -m jaxcal.experiments.NAME`` (configurations under ``experiments/``)."""
