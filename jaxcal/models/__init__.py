"""Calibration models: touch pixels -> the simulator target that lands the real finger there."""

from jaxcal.models.m1 import M1 as M1
