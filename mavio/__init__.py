"""MAVLink plumbing shared by the simulator and the ground station.

URLs, the real SITLs' port layouts, key files, fingerprints, the signing policy (one
``check_signature``), framing helpers, the signing epoch, the MAVLink frame conventions (ENU/NED,
geodetic tangent plane) and one error hierarchy.
Below ``sim`` and ``gcs``.
May import: the standard library, numpy, pymavlink. Never imports anything else of ours.

Modules: :mod:`mavio.errors`, :mod:`mavio.urls`, :mod:`mavio.keys`, :mod:`mavio.framing`,
:mod:`mavio.signing`, :mod:`mavio.geo`, :mod:`mavio.ports`.
"""
