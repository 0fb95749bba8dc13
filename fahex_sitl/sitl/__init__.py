"""The SITL: one simulated vehicle served over MAVLink as PX4 serves one, in three rooms whose imports run one way::

    process  ->  vehicle  ->  autopilot  ->  fahex_sitl.sim, .model, .control, .allocation, .mavlink, .mission, ...

:mod:`.process` (``fahex-sitl run``)
    The process: the run arguments and their checks, the stack of one vehicle, the UDP links (the one owner of
    sockets), the pacer, the tlog, the console, the daemon loop. May import the two other rooms.
:mod:`.vehicle` (the MAVLink side)
    What a ground station sees: the router, the command and message handlers (plain functions of a small declared
    context), the setpoint decoders, the telemetry encoders and producers, the PX4 parameters, the file services,
    the winch, the boot clock. It decodes; the autopilot receives typed calls. May import the autopilot, never the
    process.
:mod:`.autopilot`
    The vehicle's behaviour: modes, arming, the mission executor, offboard, failsafes, the local frame and the
    geofence; no socket, no clock, no MAVLink framing. Imports neither of the other two rooms.

Every room may import what lies below the SITL (the closed loop, the model, the protocol servers of
:mod:`fahex_sitl.mavlink`, the mission store); nothing in the SITL imports the command line, the test harness, the
benchmarks, the campaigns or the design toolkit. :data:`LAYERS` declares the order; ``tests/test_layers.py`` holds
every import of the package to it.
"""

#: The rooms of the SITL, highest first: a module may import its own room or a lower one, never a higher one.
LAYERS = (("process",), ("vehicle",), ("autopilot",))
