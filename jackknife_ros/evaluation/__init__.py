"""Scoring the observer and its baselines against truth: alarm times, lead, errors, false alarms."""
