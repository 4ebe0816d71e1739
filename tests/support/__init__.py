"""Helpers the tests share: non-NICO arm models, URDF fixtures, synthetic touches for the
refinement, saved model files, a slowed twin."""
