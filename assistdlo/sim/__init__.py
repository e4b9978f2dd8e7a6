"""Synthetic RGB-D rope scenes with exact ground truth, and the sample-trial recorder."""
