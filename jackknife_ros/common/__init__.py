"""Plumbing every layer uses: config paths, YAML reading, strict JSON, optional numba."""
