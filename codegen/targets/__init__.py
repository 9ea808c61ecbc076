"""Real execution targets for verification: host C, the MicroPython VM, Cortex-M (Unicorn), AVR."""
