"""The stepper firmware's functional core: parameters, modes, balancer, swing-up and traverse as pure steps."""
