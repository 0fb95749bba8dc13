"""The SITL's process room: ``fahex-sitl run`` as one process serving one vehicle.

:mod:`.run_args` (the options, their checks and the PX4 port layout, into a ``DaemonConfig``), :mod:`.stack` (one
vehicle's objects, wired: closed loop, parameters, mission store, autopilot, MAVLink side, flight log),
:mod:`.links` (the UDP links: the one owner of sockets, parsing and signing), :mod:`.pacer` (the sleep-debt pacer),
:mod:`.tlog`, :mod:`.console` (the flight events on stderr), :mod:`.addresses` and :mod:`.daemon` (the loop).

May import :mod:`fahex_sitl.sitl.vehicle`, :mod:`fahex_sitl.sitl.autopilot` and what lies below the SITL; nothing
in the SITL imports it.
"""
