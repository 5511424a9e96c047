"""The vsbot ground station: MAVLink 2 missions, modes, parameters and telemetry (``vsbot gcs``)."""
