"""The J1939-like CAN bus (spec ``can.md``): identifiers, the DBC-backed codec, frame health,
python-can transports, and observer sensor samples assembled from decoded groups."""
