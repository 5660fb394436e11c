"""The J1939-like CAN bus (spec ``can.md``), on top of cantools and python-can.

* :mod:`~jackknife_ros.can.ids`: 29-bit identifiers, addresses, hubs and channels.
* :mod:`~jackknife_ros.can.groups`: the frames' domain values in SI units.
* :mod:`~jackknife_ros.can.database`: the DBC (``config/j1939.dbc``) and raw value screening.
* :mod:`~jackknife_ros.can.encoder` / :mod:`~jackknife_ros.can.decoder`: frames from and to
  domain values, with the XBR-style counter and checksum on control frames and DM1 over TP.BAM.
* :mod:`~jackknife_ros.can.health`: per-consumer statistics and timeouts on caller time.
* :mod:`~jackknife_ros.can.intervention` / :mod:`~jackknife_ros.can.intervention_receiver`: the
  stability controller's XBR and axle-group frames, and the brake controller's strict view of them.
* :mod:`~jackknife_ros.can.transport`: python-can transports.
* :mod:`~jackknife_ros.can.sensors`: observer sensor samples assembled from decoded groups.
"""
