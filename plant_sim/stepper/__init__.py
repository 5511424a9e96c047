"""The stepper's plant: its model, its MuJoCo scene and its CAN node."""
