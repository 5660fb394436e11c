"""jackknife_ros: hitch-angle observer and jackknife warning for tractor-semitrailers."""

__version__ = '0.1.0'
