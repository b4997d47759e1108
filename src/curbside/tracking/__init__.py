"""Multi-object box tracking (seed paper 003): batched UKF / EKF / KF filters, gated Hungarian
assignment, track management; an AB3DMOT-style baseline to compare against."""
from .filters import EKF, KF, UKF, FilterParams, make_filter
from .tracker import Tracker, TrackerParams, TrackRecord, track_frames

__all__ = ["EKF", "KF", "UKF", "FilterParams", "make_filter", "Tracker", "TrackerParams", "TrackRecord", "track_frames"]
