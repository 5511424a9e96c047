"""The ``vsbot`` command line: launches and connects firmware, plant and ground station processes."""
