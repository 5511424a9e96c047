"""What both plants share: the plant CAN node base, sensor models and the plant process's loop."""
