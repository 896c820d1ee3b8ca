"""Data: tremor recordings (file format, loader) and experiment protocols (synthetic recordings)."""

from .protocols import (Protocol, fig3_protocol, recording_inputs, sensor_noise, sinusoid_protocol,
    synthetic_recording)
from .recordings import CHANNELS, COLUMNS, FORMAT, STIM_COLUMNS, Recording, load_recording, save_recording

__all__ = ["Protocol", "fig3_protocol", "recording_inputs", "sensor_noise", "sinusoid_protocol",
           "synthetic_recording", "CHANNELS", "COLUMNS", "FORMAT", "STIM_COLUMNS", "Recording", "load_recording",
           "save_recording"]
