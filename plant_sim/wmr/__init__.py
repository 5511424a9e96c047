"""The wheeled mobile robot's plant: its physics (generated model, MuJoCo) and its CAN node."""
