"""What the ground station and the simulator agree on: the neutral layer.

The layers only point down (issue 13)::

    controllers/   pure math (numpy)
         ^
    asv_interface/ frames, MAVLink vocabulary, mission config schema + loader, signing,
         ^         host checks, ArduPilot parameter names/ranges, fault-spec grammar,
         |         logging/version helpers
    gcs/  vehicle_sim/
      \\______ gcs/transport_inproc.py (the one adapter that builds the simulated world)

``asv_interface`` imports ``controllers`` and third-party packages only; never ``gcs`` or
``vehicle_sim`` (tests/test_import_layers.py checks the whole graph).
"""
