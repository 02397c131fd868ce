"""The second paper's LeRobot policy types, one folder each as LeRobot lays them out:
`configuration_<name>.py`, `modeling_<name>.py`, `processor_<name>.py` (today: `fewshot_bc`)."""
