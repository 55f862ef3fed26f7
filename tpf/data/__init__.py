"""The data schema (read, write, atomic writes) and the shipped data, as package data."""

from .shipped import DATA_DIR_ENV, data_dir, shipped_path
from .schema import (AMBIENT_TOLERANCE_K, COLUMNS, RIG_KEYS, TRIAL_PATTERN, IdentificationData, RigInfo, Trial,
                     atomic_write_text, read_directory, read_rig_json, read_trial, trial_filename, write_rig_json,
                     write_trial)

__all__ = ["COLUMNS", "RIG_KEYS", "TRIAL_PATTERN", "RigInfo", "Trial", "IdentificationData", "trial_filename",
           "read_rig_json", "read_trial", "read_directory", "write_trial", "write_rig_json", "atomic_write_text",
           "AMBIENT_TOLERANCE_K", "DATA_DIR_ENV", "data_dir", "shipped_path"]
