"""Protocol-layer tests: DBC lint, E2E CRC, codec golden vectors and cantools agreement, rejections, bus load."""
