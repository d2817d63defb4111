"""kinecal: kinematic calibration of serial robot arms."""

__version__ = "0.1.0"
