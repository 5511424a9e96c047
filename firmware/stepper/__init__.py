"""The stepper's firmware: its CAN node, vehicle and MAVLink composition."""
