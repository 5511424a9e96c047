"""The wheeled mobile robot's firmware (paper 1): its CAN node, vehicle and MAVLink composition."""
