"""muav: the application on top of the three packages.

``muav_core`` is the mathematics and the MAVLink seam; ``sim_vehicles`` (the emulated
team and radar payload) and ``ground_station`` (the station) are siblings above it that
never import each other. This package is the top layer, which may import all three:

* :mod:`muav.cli` - the ``muav`` command's dispatcher;
* :mod:`muav.demo` - ``muav demo``: a fleet (emulated, or ArduPlane SITL and the radar
  payload) started beside a ground station;
* :mod:`muav.sitl` - ``muav sitl``: the ArduPlane SITL launcher; :mod:`muav.px4sitl`, the
  PX4 SITL launcher, and :mod:`muav.px4probe`, which flies PX4 from a station's side;
* :mod:`muav.calibrate` - fitting the emulated airframe to SITL heading steps;
* :mod:`muav.faultgrid` - the lossy-link sweep of fleet and station;
* :mod:`muav.gcs_bench`, :mod:`muav.fleet_bench`, :mod:`muav.web_bench` - benchmarks.

docs/architecture.md describes the layers and the seams between them.
"""
