"""Bag I/O in one place: CDR bytes (cdr, bulk), the MCAP chunk reader (mcap_index), reading bags
into tracks (read), writing them (write), rebuilding a killed run's bag (recover), synthetic bags
for tests and benchmarks (synth)."""

from .read import AnalysisError, BagData, load, locate
from .recover import recover

__all__ = ["AnalysisError", "BagData", "load", "locate", "recover"]
