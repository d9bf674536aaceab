"""Visualisation of planetsim runs with Rerun: write/stream recordings and read them back."""

from viewer.colormap import density_colors
from viewer.inspect import RecordingSummary, read_recording, recording_is_complete, repair_recording
from viewer.recording import ClassRecording, Recording, check_connect_url, check_serve_port

__all__ = [
    "ClassRecording",
    "Recording",
    "RecordingSummary",
    "check_connect_url",
    "check_serve_port",
    "density_colors",
    "read_recording",
    "recording_is_complete",
    "repair_recording",
]
