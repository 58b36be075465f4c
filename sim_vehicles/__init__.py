"""sim_vehicles: an emulated fixed-wing team that speaks MAVLink 2 like ArduPlane in GUIDED.

* :mod:`sim_vehicles.aircraft` - one aircraft: eq. 3 dynamics, ArduPlane command semantics.
* :mod:`sim_vehicles.radar` - bistatic measurements of the simulated truth target.
* :mod:`sim_vehicles.fleet` - the world: N aircraft, the target, the clock, the sockets.
* :mod:`sim_vehicles.cli` - ``muav vehicles`` and ``muav radar``.
"""
