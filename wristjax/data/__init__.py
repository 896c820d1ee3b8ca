"""Data: tremor recordings (file format, loader), experiment protocols (synthetic recordings), raw IMU
traces with FES event tables, and tremor episodes in a rate trace."""

from .episodes import Episode, TremorEpisodes, detect_episodes, frequency_distribution
from .events import Events, events_to_stim, load_events
from .imu import TREMOR_BAND, AxisInfo, ImuRecording, load_imu, tremor_axis
from .protocols import Protocol, fig3_protocol, recording_inputs, sensor_noise, sinusoid_protocol, synthetic_recording
from .recordings import CHANNELS, COLUMNS, FORMAT, STIM_COLUMNS, UNITS, Recording, load_recording, save_recording

__all__ = ["Protocol", "fig3_protocol", "recording_inputs", "sensor_noise", "sinusoid_protocol",
           "synthetic_recording", "CHANNELS", "COLUMNS", "FORMAT", "STIM_COLUMNS", "UNITS", "Recording",
           "load_recording", "save_recording", "Events", "events_to_stim", "load_events", "TREMOR_BAND", "AxisInfo",
           "ImuRecording", "load_imu", "tremor_axis", "Episode", "TremorEpisodes", "detect_episodes",
           "frequency_distribution"]
