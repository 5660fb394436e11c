"""Closed-loop mitigation: the stability controller (strategy, estimation, CAN frames) and its in-process harness."""
