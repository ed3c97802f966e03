"""The ground station: mission logic, vessel transports (in-process, MAVLink), recording."""
