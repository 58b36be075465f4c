"""The only part of muav that knows MAVLink.

* :mod:`muav_core.mavlink.dialect` generates and registers our dialect (``muav.xml``);
  it is the only module that imports pymavlink's generator or a generated dialect.
* :mod:`muav_core.mavlink.translate` converts messages <-> SI domain values.
* :mod:`muav_core.mavlink.links` opens links from URLs (udpin, udpout, tcp, tcpin, serial,
  tlog, mem); :mod:`~muav_core.mavlink.framing`, :mod:`~muav_core.mavlink.transport`,
  :mod:`~muav_core.mavlink.stream_link`, :mod:`~muav_core.mavlink.local_links`,
  :mod:`~muav_core.mavlink.serial_link` and :mod:`~muav_core.mavlink.selective_udp`
  hold the transports.

Importing this package does not generate anything; the submodules do on first use.
"""
