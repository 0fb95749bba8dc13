"""The SITL's MAVLink side: what a ground station sees of the vehicle, as state machines without sockets.

:mod:`.mavlink_vehicle` (the router: messages and the wall time in, messages to send out) and the modules it routes
to, each declaring its handlers in tables: :mod:`.commands`, :mod:`.connection`, :mod:`.offboard_messages`
(setpoint messages decoded into typed setpoints), :mod:`.flight_mode_link`, :mod:`.failure_policy`,
:mod:`.file_services`. Handlers are functions of :class:`~.context.VehicleContext`. Telemetry: :mod:`.telemetry`,
:mod:`.telemetry_streams` (pure encoders of a snapshot), :mod:`.producers`. Also :mod:`.params` (the PX4
parameters), :mod:`.winch` (the payload winch, compid 169) and :mod:`.clock` (the boot clock of MAVLink time).

May import :mod:`fahex_sitl.sitl.autopilot` and what lies below the SITL, never :mod:`fahex_sitl.sitl.process`.
"""
