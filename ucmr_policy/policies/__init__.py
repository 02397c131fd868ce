"""LeRobot policy types, one folder each: `configuration_<name>.py`, `modeling_<name>.py`, `processor_<name>.py`."""
