"""Evaluation: tracking metrics, bag I/O, reports and plots, the experiment runner and the `vs6577` CLI."""
