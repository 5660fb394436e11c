"""The on-vehicle observer: sensor input assembly and conditioning, the hitch-angle EKF and its
compiled kernels, the phase-plane jackknife warning, and the two baselines (spec ``models.md`` §8)."""
