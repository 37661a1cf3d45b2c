"""Virtual instruments and the DAQ chain (dynamometer, axle-box accelerometers, rail
3D sensor, CAN emulation). Built on the solver's physical state blocks."""
