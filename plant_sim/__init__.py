"""The vsbot plant simulator: robot physics and sensors, seen by the firmware only as CAN frames.

``common/`` holds what both plants share (CAN node base, sensor models, the process loop); ``wmr/`` and
``stepper/`` each vehicle's physics, MuJoCo model and CAN node.
"""
