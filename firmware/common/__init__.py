"""What both vehicles' firmware shares, vehicle-blind: CAN node base, MAVLink, failsafes, telemetry."""
