"""Benchmarks: ``python -m jaxcal.bench NAME``. Each prints one JSON object as its last stdout
line with the machine, the library versions and every figure it measured."""
