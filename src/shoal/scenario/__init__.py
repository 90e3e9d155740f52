"""What an experiment is: the scenario dataclasses, the paper's preset, and scenario files (TOML,
validated).
"""
