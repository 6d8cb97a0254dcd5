"""Bag I/O in one place: whole topics decoded in bulk (bulk), the MCAP chunk reader (mcap_index),
reading bags into tracks (read), the MCAP writer (mcap_write), a rosbag2 bag written
(rosbag2_write), the evaluator's recorder (write), rebuilding a killed run's bag (recover),
synthetic bags for tests and benchmarks (synth)."""

from .read import AnalysisError, BagData, load, locate
from .recover import recover

__all__ = ["AnalysisError", "BagData", "load", "locate", "recover"]
