"""The online P3DTrack tracker (DeepSORT-like tracklets, ByteTrack stages, 3D Kalman filter)."""

from model.track.config import ABLATIONS, PRESETS, TrackerConfig, make_config, parse_settings
from model.track.tracker import Tracker, track_sequence

__all__ = ["ABLATIONS", "PRESETS", "Tracker", "TrackerConfig", "make_config", "parse_settings", "track_sequence"]
