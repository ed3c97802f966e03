"""The ground station: mission logic, vessel transports (in-process, MAVLink), recording.

What it shares with the simulator (frames, config, signing, MAVLink vocabulary, logging
and version helpers) lives in :mod:`asv_interface`.
"""
