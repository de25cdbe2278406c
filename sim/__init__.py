"""The vehicle side: simulated quadrotors that speak MAVLink like ArduPilot or PX4 (``formation sim``).

- ``physics``, ``lowlevel``, ``fleet``, ``wind``, ``params``  rigid-body dynamics, motors, drag, cascaded PID
- ``estimator``   what the vehicle reports: GPS-grade, RTK-grade or exact positions
- ``autopilot``   the two autopilot flavours at the MAVLink level (modes, commands, parameters, telemetry)
- ``server``      the vehicles' loop, lockstep, scripted faults, the truth log
- ``transport``   each vehicle's port in a real SITL's layout (PX4 UDP, ArduPilot TCP) or the simulator's own
- ``faults``, ``impair``, ``netem``  scripted faults and link impairments
- ``signing``     the simulator's MAVLink 2 signing codec (policy in :mod:`mavio.signing`)
- ``cli``         ``formation sim`` arguments

May import: ``scenario`` (the vehicle world), ``mavio``, ``rundir``, the standard library, numpy,
numba, pymavlink, yaml. Never imports ``control``, ``gcs`` or ``formation``: it knows nothing of the
control law and meets the ground station only in MAVLink bytes.
"""
