"""The vsbot firmware: what the robot's embedded controller runs, as its own process (CAN frames in and out).

``common/`` holds what both vehicles share, vehicle-blind (CAN node base, MAVLink, failsafe timing, telemetry
publisher, the process loop); ``wmr/`` and ``stepper/`` each vehicle's node, vehicle and MAVLink composition.
Inside each, ``core/`` is the functional core: pure steps that never import the shell (pyproject.toml's
import-linter contracts).
"""
