"""The calibration procedure (the paper's six steps) and its data types."""
