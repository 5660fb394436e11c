"""The simulated tractor-semitrailer: compiled planar multibody equations, ten spinning hubs,
combined-slip tires, load transfer, and the plant-only configuration."""
